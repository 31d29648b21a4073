"""The FMUs' ports: how the signals of :mod:`..signals` map onto the core's records, once.

The Controller, Allocator and Plant FMUs and the in-process :class:`~.closed_loop.ReferenceLoop`
all make their units, feed them and read their outputs through these functions: an input a wrapper
reads, a parameter default, the control period at initialisation or the balance names exist here
only, and the FMU run reproduces the reference loop bit for bit (``tests/test_closed_loop_fmu.py``).

Values come as a mapping by signal or parameter name (an FMU's variables, or the reference loop's
dictionaries); a parameter left out of it takes its default.

A module a unit (:mod:`.controller`, :mod:`.allocator`, :mod:`.plant`), so that an FMU imports
its own unit's laws only; :mod:`.vehicle` is the vehicle data they share.
"""
