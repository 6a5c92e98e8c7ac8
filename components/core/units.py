"""Unit strings (Modelica/FMI style, e.g. ``N.m.s/rad``, ``mm``, ``deg/s``) to SI base-unit
exponents with the factor (and offset) that converts a value into SI."""

from __future__ import annotations

import math
import re

from fmpy.model_description import BaseUnit, Unit

#: a unit's SI base exponents, the factor to its coherent SI unit, and the offset (degC only)
_BASE: dict[str, tuple[dict[str, int], float, float]] = {
    "kg": ({"kg": 1}, 1.0, 0.0),
    "g": ({"kg": 1}, 1e-3, 0.0),
    "m": ({"m": 1}, 1.0, 0.0),
    "s": ({"s": 1}, 1.0, 0.0),
    "A": ({"A": 1}, 1.0, 0.0),
    "K": ({"K": 1}, 1.0, 0.0),
    "mol": ({"mol": 1}, 1.0, 0.0),
    "cd": ({"cd": 1}, 1.0, 0.0),
    "rad": ({"rad": 1}, 1.0, 0.0),
    "deg": ({"rad": 1}, math.pi / 180, 0.0),
    "min": ({"s": 1}, 60.0, 0.0),
    "h": ({"s": 1}, 3600.0, 0.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0, 0.0),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, 1.0, 0.0),
    "bar": ({"kg": 1, "m": -1, "s": -2}, 1e5, 0.0),
    "J": ({"kg": 1, "m": 2, "s": -2}, 1.0, 0.0),
    "W": ({"kg": 1, "m": 2, "s": -3}, 1.0, 0.0),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0, 0.0),
    "Hz": ({"s": -1}, 1.0, 0.0),
}
_PREFIX = {"p": 1e-12, "n": 1e-9, "u": 1e-6, "µ": 1e-6, "m": 1e-3, "c": 1e-2, "d": 0.1, "h": 1e2, "k": 1e3, "M": 1e6}
_OFFSET = {"degC": ({"K": 1}, 1.0, 273.15)}  # only as the whole unit
_FACTOR = re.compile(r"^([A-Za-zµ]+)(-?\d+)?$")


def _symbol(name: str, unit: str) -> tuple[dict[str, int], float, float]:
    if name in _BASE:
        return _BASE[name]
    if name[:1] in _PREFIX and name[1:] in _BASE and name[1:] != "kg":
        base, factor, _ = _BASE[name[1:]]
        return base, _PREFIX[name[:1]] * factor, 0.0
    raise ValueError(f"unknown unit factor {name!r} in {unit!r}")


def definition(unit: str) -> tuple[dict[str, int], float, float]:
    """(SI base exponents, factor, offset) of a unit string: value in SI = value * factor + offset;
    ValueError names an unknown factor."""
    if unit in _OFFSET:
        return _OFFSET[unit]
    result: dict[str, int] = {}
    scale = 1.0
    numerator, _, denominator = unit.partition("/")
    for part, sign in ((numerator, 1), (denominator, -1)):
        for factor in filter(None, part.split(".")):
            if factor == "1":
                continue
            match = _FACTOR.match(factor)
            if not match:
                raise ValueError(f"unknown unit factor {factor!r} in {unit!r}")
            base, f, _ = _symbol(match.group(1), unit)
            power = sign * int(match.group(2) or 1)
            scale *= f**power
            for name, exp in base.items():
                result[name] = result.get(name, 0) + power * exp
    return {k: v for k, v in result.items() if v}, scale, 0.0


def exponents(unit: str) -> dict[str, int]:
    """Base-unit exponents of a coherent SI unit string; ValueError names an unknown factor or a
    unit that is not coherent (``mm``, ``deg``: our FMUs declare SI units)."""
    exps, factor, offset = definition(unit)
    if factor != 1.0 or offset != 0.0:
        raise ValueError(f"{unit!r} is not a coherent SI unit (factor {factor!r}, offset {offset!r})")
    return exps


def unit_definitions(units: set[str]) -> list[Unit]:
    """fmpy Unit objects with their base units, sorted by name."""
    return [Unit(name=u, baseUnit=BaseUnit(**exponents(u))) for u in sorted(units)]
