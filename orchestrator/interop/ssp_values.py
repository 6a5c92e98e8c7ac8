"""SSP parameter values (``ssv:ParameterSet``, inline or in ``.ssv`` files) as scenario values, and
the unit conversion of a value into its FMU variable's unit.

Every SSV value type is read as the scenario's value of that type: reals (``Real``, ``Float64``,
``Float32``) as floats, integers as ints, ``Boolean`` as true/false, ``String`` as text,
``Enumeration`` as its item's name, ``Binary`` as its hex text; SSP 2.0 arrays (a space-separated
list, or ``Value`` children) as lists. A real with a ``unit`` other than its variable's is converted
through both units' SI definitions (the set's ``Units``, the SSD's, the FMU's ``UnitDefinitions``);
units of different dimensions, or one without a definition, are refused in one line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lxml import etree

from orchestrator.cosim.run.units import EXPONENTS
from orchestrator.cosim.run.units import Definition as Unit
from orchestrator.errors import UserError
from orchestrator.interop.ssp_format import INTEGERS, REALS, SSC, SSV, q


@dataclass
class Value:
    """One parameter value with its unit (None: none given) and where it was read, for messages."""

    value: object
    unit: str | None
    where: str


def _number(text: str, kind: str, where: str) -> float | int:
    try:
        if kind in REALS:
            value = float(text)
            if not math.isfinite(value):
                raise ValueError
            return value
        return int(text)
    except ValueError:
        raise UserError(f"{where}: {text!r} is not {'a number' if kind in REALS else 'an integer'}") from None


def _boolean(text: str, where: str) -> bool:
    if text.strip() in ("true", "1"):
        return True
    if text.strip() in ("false", "0"):
        return False
    raise UserError(f"{where}: {text!r} is not a Boolean (true, false, 1 or 0)")


def parse_value(element, where: str) -> Value:
    """The value of an ssv:Parameter's type element (``<ssv:Real value="1" unit="m"/>`` ...)."""
    if element is None:
        raise UserError(f"{where}: the parameter has no value element")
    kind = etree.QName(element).localname
    array = element.getparent().find(q(SSC, "Dimension")) is not None
    if kind in REALS or kind in INTEGERS and kind != "Enumeration":
        text = element.get("value")
        if text is None:
            raise UserError(f"{where}: the {kind} value has no value attribute")
        values = [_number(t, kind, where) for t in text.split()]
        if len(values) != 1 or array:
            return Value(values, element.get("unit") if kind in REALS else None, where)
        return Value(values[0], element.get("unit") if kind in REALS else None, where)
    if kind in ("Boolean", "String", "Enumeration", "Binary"):
        items = [v.get("value", "") for v in element.iterfind(q(SSV, "Value"))]
        if not items and element.get("value") is None:
            raise UserError(f"{where}: the {kind} value has no value attribute")
        texts = (
            items
            if items
            else (
                [element.get("value")] if kind in ("String", "Binary", "Enumeration") else element.get("value").split()
            )
        )
        values = [_boolean(t, where) for t in texts] if kind == "Boolean" else texts
        if kind == "Binary":
            for t in values:
                try:
                    bytes.fromhex(t)
                except ValueError:
                    raise UserError(f"{where}: {t!r} is not hexadecimal bytes") from None
        return Value(values if items or len(values) != 1 or array else values[0], None, where)
    raise UserError(
        f"{where}: {kind} values are not supported (Real, Float, Integer, Int/UInt, Boolean, "
        f"String, Enumeration and Binary are)"
    )


def units(element) -> dict[str, Unit]:
    """name -> SI definition of the ssc:Unit children of an ``ssd:Units`` or ``ssv:Units`` element."""
    out: dict[str, Unit] = {}
    if element is None:
        return out
    for u in element.iterfind(q(SSC, "Unit")):
        base = u.find(q(SSC, "BaseUnit"))
        if base is None:
            continue
        try:
            out[u.get("name", "")] = (
                tuple(int(base.get(e, "0")) for e in EXPONENTS),
                float(base.get("factor", "1")),
                float(base.get("offset", "0")),
            )
        except ValueError:
            raise UserError(f"unit {u.get('name')!r}: its BaseUnit holds a non-number") from None
    return out


def convert(value: Value, to: str, ssp_units: dict[str, Unit], fmu: dict[str, Unit]):
    """``value`` in the unit ``to`` (its variable's); unchanged when either has no unit or they agree."""
    if not value.unit or not to or value.unit == to or isinstance(value.value, bool):
        return value.value
    a, b = ssp_units.get(value.unit) or fmu.get(value.unit), fmu.get(to) or ssp_units.get(to)
    if a is None or b is None:
        missing = value.unit if a is None else to
        raise UserError(
            f"{value.where}: unit {value.unit!r} differs from the variable's {to!r} and {missing!r} "
            f"has no definition to convert by"
        )
    if a[0] != b[0]:
        raise UserError(
            f"{value.where}: unit {value.unit!r} does not convert to the variable's {to!r} (different dimensions)"
        )
    if a[1:] == b[1:]:
        return value.value

    def one(x: float) -> float:
        return (x * a[1] + a[2] - b[2]) / b[1]

    return [one(x) for x in value.value] if isinstance(value.value, list) else one(value.value)
