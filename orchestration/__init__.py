"""Co-simulation orchestration: SSP loader, fmpy master algorithm, results, command line.

The pieces follow libcosim's separation:

- :mod:`orchestration.ssp`: the *system structure*, parsed from SSD/SSV/SSM files
  or an ``.ssp`` archive, validated against the SSP 1.0 schema and checked
  without running any FMU code;
- :mod:`orchestration.model_description`: what is read of an FMU before it runs;
  :mod:`orchestration.slave`: the *slave adapter* over ``fmpy`` and the ``Slave``
  protocol; :mod:`orchestration.execution`: the *execution* (owns
  integer-nanosecond time and the slaves); :mod:`orchestration.algorithm`: the
  fixed-step *algorithm* (Gauss-Seidel or Jacobi, one step multiple per
  component) and its call order; :mod:`orchestration.checks`: the static checks
  against the FMUs; :mod:`orchestration.builder`: an execution from a system
  structure (:mod:`orchestration.master` gathers them);
- :mod:`orchestration.results`: *observers* that record time series, write
  CSV and Parquet, show progress and summarise a run;
- :mod:`orchestration.cli`: the ``microraptor`` command line.
"""

__all__ = ["ssp", "model_description", "slave", "execution", "algorithm", "checks", "builder", "master", "results",
           "cli"]
