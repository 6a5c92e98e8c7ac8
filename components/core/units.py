"""Unit strings (Modelica/FMI style, e.g. ``N.m.s/rad``) to SI base-unit exponents."""

from __future__ import annotations

import re

from fmpy.model_description import BaseUnit, Unit

_BASE = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
}
_FACTOR = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def exponents(unit: str) -> dict[str, int]:
    """Base-unit exponents of a unit string; ValueError names an unknown factor."""
    result: dict[str, int] = {}
    numerator, _, denominator = unit.partition("/")
    for part, sign in ((numerator, 1), (denominator, -1)):
        for factor in filter(None, part.split(".")):
            if factor == "1":
                continue
            match = _FACTOR.match(factor)
            if not match or match.group(1) not in _BASE:
                raise ValueError(f"unknown unit factor {factor!r} in {unit!r}")
            power = sign * int(match.group(2) or 1)
            for base, exp in _BASE[match.group(1)].items():
                result[base] = result.get(base, 0) + power * exp
    return {k: v for k, v in result.items() if v}


def unit_definitions(units: set[str]) -> list[Unit]:
    """fmpy Unit objects with their base units, sorted by name."""
    return [Unit(name=u, baseUnit=BaseUnit(**exponents(u))) for u in sorted(units)]
