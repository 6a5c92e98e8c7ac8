"""The units at a connection's two ends, compared by their SI base exponents.

A unit's definition (exponents of kg, m, s, A, K, mol, cd, rad, then the factor and offset into
SI) is its FMU's ``UnitDefinitions`` entry, else read from its name (``components.core.units``).
Ends of one dimension and scale connect as they are; of one dimension and another scale only
through a factor and offset that convert the one into the other (deg -> rad: factor pi/180).
An end without a unit is not checked; ``units = "ignore"`` on a connection skips the check.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from components.core.units import definition as parse
from orchestrator.errors import UserError

if TYPE_CHECKING:
    from orchestrator.cosim.run.scenario import Connection

EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
Definition = tuple[tuple[int, ...], float, float]  # (exponents as in EXPONENTS, factor, offset)
RTOL = 1e-9  # a connection's factor and offset equal the conversion to this, relative


def fmu_definitions(md) -> dict[str, Definition]:
    """name -> definition of an fmpy ModelDescription's unit definitions (those with a BaseUnit)."""
    out = {}
    for u in getattr(md, "unitDefinitions", None) or []:
        b = getattr(u, "baseUnit", None)
        if b is not None:
            out[u.name] = (
                tuple(int(getattr(b, e, 0) or 0) for e in EXPONENTS),
                float(b.factor if b.factor is not None else 1.0),
                float(b.offset or 0.0),
            )
    return out


def variable_units(md) -> dict[str, str]:
    """variable name -> its unit (its own, else its declared type's) of an fmpy ModelDescription."""
    out = {}
    for v in md.modelVariables:
        unit = v.unit or getattr(v.declaredType, "unit", None)
        if unit:
            out[v.name] = unit
    return out


def resolve(unit: str, defined: dict[str, Definition]) -> Definition | None:
    """A unit's definition: ``defined``'s (an FMU's, an SSP's), else read from its name; None if neither."""
    if unit in defined:
        return defined[unit]
    try:
        exps, factor, offset = parse(unit)
    except ValueError:
        return None
    return tuple(exps.get(e, 0) for e in EXPONENTS), factor, offset


def dimension(d: Definition) -> str:
    """``rad.s-1``: the exponents as a unit string (``1`` for none)."""
    return ".".join(f"{e}{p if p != 1 else ''}" for e, p in zip(EXPONENTS, d[0], strict=True) if p) or "1"


def conversion(a: Definition, b: Definition) -> tuple[float, float]:
    """(factor, offset) that turn a value in unit ``a`` into unit ``b`` (same dimension)."""
    return a[1] / b[1], (a[2] - b[2]) / b[1]


def _close(x: float, y: float) -> bool:
    return math.isclose(x, y, rel_tol=RTOL, abs_tol=RTOL * max(1.0, abs(y)))


def problem(
    source: tuple[str, dict[str, Definition]],
    target: tuple[str, dict[str, Definition]],
    factor: float = 1.0,
    offset: float = 0.0,
) -> str:
    """Why a connection from a unit to a unit (each with the definitions it is read by) through
    ``factor`` and ``offset`` is wrong, '' when it is right or an end has no unit."""
    (a_name, a_defs), (b_name, b_defs) = source, target
    if not a_name or not b_name:
        return ""
    if a_name == b_name and (a_name not in a_defs or a_name not in b_defs or a_defs[a_name] == b_defs[b_name]):
        a = b = resolve(a_name, a_defs) or ((), 1.0, 0.0)
    else:
        a, b = resolve(a_name, a_defs), resolve(b_name, b_defs)
        if a is None or b is None:
            missing = a_name if a is None else b_name
            return f"unit {missing!r} has no definition to compare the units by"
        if a[0] != b[0]:
            return f"the units differ ({a_name} is {dimension(a)}, {b_name} is {dimension(b)})"
    k, d = conversion(a, b)
    if _close(factor, k) and _close(offset, d):
        return ""
    expected = f"factor = {k!r}" + (f", offset = {d!r}" if d else "")
    given = f"factor {factor!r}" + (f", offset {offset!r}" if offset else "")
    if (k, d) == (1.0, 0.0):
        return f'{given} converts between equal units (a gain needs units = "ignore")'
    return f"{given} does not convert {a_name} into {b_name} (expected {expected})"


def check(c: Connection, source: tuple[str, dict[str, Definition]], target: tuple[str, dict[str, Definition]]) -> None:
    """UserError in one line naming both ends and their units when ``problem`` finds one."""
    why = problem(source, target, c.factor, c.offset)
    if why:
        raise UserError(
            f"{c.where}: {c.source[0]}.{c.source[1]} ({source[0]}) -> {c.target[0]}.{c.target[1]} ({target[0]}): "
            f'{why}; units = "ignore" on the connection (or --no-unit-check) connects them as they are'
        )
