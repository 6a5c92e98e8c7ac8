"""The ranges a model declares for its variables, checked against a scenario's values before
the run: FMI ``min``/``max`` of an FMU's modelDescription (a variable's own, else its declared
type's), a component's declared bounds for its Python implementation, and the range of the C
integer an FMU slave passes the value in (FMI 2.0 Integer and Enumeration are 32-bit C ints).
"""

from __future__ import annotations

import ctypes
import math
import weakref

from orchestrator.errors import UserError


def _number(text, integer: bool) -> float | int | None:
    if text is None:
        return None
    try:
        return int(text) if integer else float(text)
    except (TypeError, ValueError):
        try:
            return float(text)
        except (TypeError, ValueError):
            return None


def _c_range(ctype) -> tuple[int, int] | None:
    """The values a ctypes integer type holds (None for other types)."""
    if not isinstance(ctype, type) or not issubclass(ctype, ctypes._SimpleCData) or ctype._type_ not in "bBhHiIlLqQ":
        return None
    bits = 8 * ctypes.sizeof(ctype)
    signed = ctype(-1).value == -1
    return (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)


_DECLARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # slave -> {name: declared(...)}


def declared(slave, name: str) -> tuple[float | int, float | int] | None:
    """[low, high] of what may be set into ``name`` (inf for a missing side), or None; found once
    per slave and variable (a reused slave's runs ask again: its model and types do not change)."""
    known = _DECLARED.get(slave)
    if known is None:
        known = _DECLARED[slave] = {}
    if name not in known:
        known[name] = _declared(slave, name)
    return known[name]


def _declared(slave, name: str) -> tuple[float | int, float | int] | None:
    var = slave.variables[name]
    integer = var.fmi_type.kind == "int"
    lo = hi = None
    md = getattr(slave, "md", None)
    if md is not None:
        v = next((v for v in md.modelVariables if v.name == name), None)
        dt = getattr(v, "declaredType", None)
        lo = _number(getattr(v, "min", None) or getattr(dt, "min", None), integer)
        hi = _number(getattr(v, "max", None) or getattr(dt, "max", None), integer)
    component = getattr(getattr(slave, "stepper_", None), "component", None)
    if component is not None:
        bounds = next((c.bounds for c in component.variables if c.name == name), None)
        if bounds is not None and var.fmi_type.kind != "bool":
            lo, hi = bounds
    c = _c_range(getattr(slave, "CTYPES", {}).get(var.type))
    if c is not None:
        lo = c[0] if lo is None else max(lo, c[0])
        hi = c[1] if hi is None else min(hi, c[1])
    if lo is None and hi is None:
        return None
    return (-math.inf if lo is None else lo, math.inf if hi is None else hi)


def check(slave, name: str, value, where: str) -> None:
    """UserError naming the variable, the value and the range when a number lies outside it."""
    values = value if isinstance(value, list) else [value]
    numbers = [v for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
    if not numbers:
        return
    bounds = declared(slave, name)
    if bounds is None:
        return
    lo, hi = bounds
    for v in numbers:
        if not lo <= v <= hi:
            raise UserError(
                f"{where}: {v!r} is outside the range [{lo:g}, {hi:g}] that {slave.model} declares for {name}"
                if isinstance(lo, float) or isinstance(hi, float)
                else f"{where}: {v!r} is outside the range [{lo}, {hi}] that {slave.model} declares for {name}"
            )
