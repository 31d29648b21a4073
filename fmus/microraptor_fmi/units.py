"""FMI 2.0 ``UnitDefinitions`` for the SI units the project uses."""

from __future__ import annotations

from collections.abc import Iterable
from xml.etree.ElementTree import Element, SubElement

# unit -> SI base-unit exponents (FMI 2.0 BaseUnit attributes)
_BASE: dict[str, dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "kg/m3": {"kg": 1, "m": -3},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "1/rad": {"rad": -1},
    "1/s": {"s": -1},
    "us": {"s": 1},
}
_FACTOR = {"us": 1e-6}


def known_units() -> tuple[str, ...]:
    return tuple(_BASE)


def unit_definitions(units: Iterable[str]) -> Element:
    """A ``<UnitDefinitions>`` element for ``units`` (each must be known)."""
    root = Element("UnitDefinitions")
    for u in units:
        if u not in _BASE:
            raise ValueError(f"unit '{u}' has no FMI definition; add it to microraptor_fmi/units.py")
        unit = SubElement(root, "Unit", name=u)
        attrs = {k: str(v) for k, v in _BASE[u].items()}
        if u in _FACTOR:
            attrs["factor"] = repr(_FACTOR[u])
        SubElement(unit, "BaseUnit", attrs)
    return root
