"""SSP 1.0 system structure: secure loading, schema validation, static checks and flattening.

A module a concept: :mod:`.records` (what an SSD holds), :mod:`.names` (element paths, columns, time),
:mod:`.documents` (bounded, secure XML), :mod:`.sources` (where files are), :mod:`.parameter_sets` (SSV, SSM,
bindings), :mod:`.elements` (the SSD as read), :mod:`.connections` (direction, units, transformations,
flattening), :mod:`.bindings` (hierarchical names), :mod:`.structure` (the flattened system) and
:mod:`.loader` (all of it in order).

A :class:`SystemStructure` is built from an SSD directory, an ``.ssd`` file or
an ``.ssp`` archive and checked without loading or running any FMU: unknown
elements and connectors, type and unit mismatches, connections along which no
data can flow, two sources into one input, duplicate names and bad step sizes
are reported as :class:`~orchestration.errors.SspError` naming the file, the line
and the element.

Nested systems (an ``ssd:System`` among the elements of a system, SSP 1.0
section 5.3) are flattened into one execution: every component of every
system, named by its element path (:func:`element_path_name`: the element
names from the top-level system down, joined by ``.``, a name holding ``.`` or
``"`` in double quotes with inner quotes doubled), connected from component to
component through the system connectors between them.  Result columns are
``<element path>.<variable>``.  The direction of each connection follows from
the kinds of its connectors (SSP 1.0 section 5.3.2), not from start and end.

Parameter bindings follow the standard (SSP 1.0 section 5.2.3, ``ParameterBinding``):

- names in a component's bindings are local to the component (FMU variable
  names); names in a system's bindings are hierarchical and relative to that
  system (``Element.name``, ``Subsystem.Element.name``, a system connector by
  its name, its value going to every component variable the connector feeds);
  a name that several variables share (names with dots) goes to each of them;
- ``prefix`` is prepended to every name of the parameter source, then an
  optional ``ParameterMapping`` (inline or an ``.ssm`` file, section 7.1) applies
  only the values it maps, each under every name it is mapped to, through the
  entry's transformation; a name that two entries map to is refused;
- among the bindings of one element, a later binding wins; a binding of a
  system wins over the bindings of the systems and components inside it;
- names that match no variable are ignored as the standard says (listed in
  :attr:`SystemStructure.unbound`, or found against the FMUs by
  :func:`orchestration.checks.check_against_fmus`); the command line warns of
  them with the closest names (``--strict-parameters``: an error).

Connections may carry ``ssc:LinearTransformation`` (``target = factor * source
+ offset``, Real only), ``ssc:BooleanMappingTransformation``,
``ssc:IntegerMappingTransformation`` (values without an entry pass unchanged)
or ``ssc:EnumerationMappingTransformation`` (between Enumeration connectors
whose types ``ssd:Enumerations`` declares), and unit conversion between
connector units defined in ``ssd:Units`` unless ``suppressUnitConversion`` is
set; along a chain through system connectors, each connection converts
between its own two connectors' units, then applies its own transformation.

Two annotations of our own (type ``org.microraptor.cosim``, prefix ``mr:``),
which other tools ignore:

- ``mr:Envelope`` on a system, a list of ``mr:Bound element= variable= min=
  max=`` on its components: physical bounds of a healthy run; the master stops
  a run that leaves them (diverged), naming the variable, its value, the bound
  and the time;
- ``mr:Delay`` on a connection: the declared break of an algebraic loop (a
  cycle of direct feed-through); the initial propagation leaves its input at
  its start value.  A loop with no such connection is refused.

XML is parsed with entity resolution, DTD loading and network access off, and
documents with a DOCTYPE are refused; every file is read bounded, and archives
are checked and extracted as :mod:`orchestration.input_files` says.
"""

from orchestration.errors import SspError

from .documents import (
    parse_xml,
    refuse_doctype,
    schema_dir,
    secure_parser,
)
from .loader import (
    load,
)
from .names import (
    NS_PER_S,
    did_you_mean,
    element_path_name,
    quote_name,
    seconds_to_ns,
    split_column,
    split_element_path,
    split_hierarchical,
)
from .parameter_sets import (
    load_ssv,
    parse_start_value,
    typed_value,
)
from .records import (
    CONNECTOR_TYPES,
    DEFAULT_SSD_NAME,
    FMU_MIME,
    MR_ANNOTATION,
    NS,
    OSP_ANNOTATION,
    SINK_KINDS,
    SOURCE_KINDS,
    SSM_MIME,
    SSV_MIME,
    Bound,
    Component,
    ComposedTransformation,
    Connection,
    Connector,
    DefaultExperiment,
    LinearTransformation,
    Location,
    MappingEntry,
    MappingTransformation,
    ParameterValue,
    SystemNode,
    Unit,
    UnitConversion,
)
from .sources import (
    resolve_input,
)
from .structure import (
    SystemStructure,
)

__all__ = [
    "SspError",
    "Bound",
    "CONNECTOR_TYPES",
    "Component",
    "ComposedTransformation",
    "Connection",
    "Connector",
    "DEFAULT_SSD_NAME",
    "DefaultExperiment",
    "FMU_MIME",
    "LinearTransformation",
    "Location",
    "MR_ANNOTATION",
    "MappingEntry",
    "MappingTransformation",
    "NS",
    "NS_PER_S",
    "OSP_ANNOTATION",
    "ParameterValue",
    "SINK_KINDS",
    "SOURCE_KINDS",
    "SSM_MIME",
    "SSV_MIME",
    "SystemNode",
    "SystemStructure",
    "Unit",
    "UnitConversion",
    "did_you_mean",
    "element_path_name",
    "load",
    "load_ssv",
    "parse_start_value",
    "parse_xml",
    "quote_name",
    "refuse_doctype",
    "resolve_input",
    "schema_dir",
    "seconds_to_ns",
    "secure_parser",
    "split_column",
    "split_element_path",
    "split_hierarchical",
    "typed_value",
]
