"""The co-simulation master, in libcosim's separation: one module a concept, gathered here.

- :mod:`orchestration.model_description`: what the master reads of an FMU before running it;
- :mod:`orchestration.slave`: the slave adapter (:class:`FmuSlave`, the :class:`Slave` protocol);
- :mod:`orchestration.execution`: the execution (slaves, connections, observers, time);
- :mod:`orchestration.algorithm`: the fixed-step algorithm and its call order;
- :mod:`orchestration.checks`: the static checks against the FMUs (connectors, bindings, loops);
- :mod:`orchestration.builder`: an execution from a system structure, and start values.
"""

from __future__ import annotations

from .algorithm import (  # noqa: F401
    FixedStepAlgorithm,
)
from .builder import (  # noqa: F401
    apply_start_values,
    build_execution,
)
from .checks import (  # noqa: F401
    FmuCheck,
    algebraic_loop,
    check_against_fmus,
    ignored,
    loop_message,
    unbound_elements,
    unbound_error,
)
from .execution import (  # noqa: F401
    Execution,
    Observer,
)
from .model_description import (  # noqa: F401
    FMI2_INTEGER_MAX,
    FMI2_INTEGER_MIN,
    VAR_TYPES,
    VariableInfo,
    coerce,
    feedthrough_of,
    inspect_fmu_archive,
    read_variables,
    settable_before_init,
    variables_of,
)
from .slave import (  # noqa: F401
    FMI2_LAST_SUCCESSFUL_TIME,
    FMI2_TERMINATED,
    FMI_STATUS,
    MAX_REASON_CHARS,
    SCHEDULES,
    EarlyEnd,
    EndRequested,
    FmuSlave,
    Slave,
)
