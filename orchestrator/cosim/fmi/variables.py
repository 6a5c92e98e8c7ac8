"""Model variables of every FMI type: what each type is, how a variable is described, how a
scenario's value for it is checked.

Types are named as in FMI 3.0 (``Float64``, ``Int8`` ... ``UInt64``, ``Boolean``, ``String``,
``Binary``, ``Enumeration``; FMI 2.0's ``Real`` is ``Float64``, ``Integer`` ``Int32``); an array
has a ``shape`` and travels flat, row-major. A scenario gives numbers, ``true``/``false``,
strings, **hex strings** for Binary (as modelDescriptions write them), an integer or item name
for Enumeration, and a TOML array (flat or nested as the shape) for an array variable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from orchestrator.errors import UserError


@dataclass(frozen=True)
class FmiType:
    name: str
    kind: str  # "float", "int", "bool", "string", "binary"
    json: str  # the jsonschema type of a recorded value
    width: int = 1  # bus slots per element (64-bit integers: the value as a float, high and low 32 bits)
    lo: int | None = None  # integer range
    hi: int | None = None


def _int(name: str, bits: int, signed: bool, width: int = 1) -> FmiType:
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    return FmiType(name, "int", "integer", width, lo, hi)


TYPES: dict[str, FmiType] = {
    t.name: t
    for t in (
        FmiType("Float64", "float", "number"),
        FmiType("Float32", "float", "number"),
        _int("Int8", 8, True),
        _int("UInt8", 8, False),
        _int("Int16", 16, True),
        _int("UInt16", 16, False),
        _int("Int32", 32, True),
        _int("UInt32", 32, False),
        _int("Int64", 64, True, 3),
        _int("UInt64", 64, False, 3),
        FmiType("Boolean", "bool", "boolean"),
        FmiType("String", "string", "string"),
        FmiType("Binary", "binary", "string"),
        _int("Enumeration", 64, True),
    )
}
FMI2_NAMES = {
    "Real": "Float64",
    "Integer": "Int32",
    "Boolean": "Boolean",
    "String": "String",
    "Enumeration": "Enumeration",
}
#: types that widen into each float type (besides itself): integers exactly representable, Float32
WIDENS_INTO = {
    "Float64": {"Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"},
    "Float32": {"Int8", "UInt8", "Int16", "UInt16"},
}
PARAMETERS = ("parameter", "structuralParameter", "input")  # what a scenario may set
RECORDABLE = ("output", "local", "input", "parameter", "calculatedParameter", "structuralParameter")
TIME_FIELD = "t"  # every message's time field: no variable may be recorded under this name


@dataclass
class VarInfo:
    """One variable of a slave. ``type`` is an FMI 3.0 type name; ``dims`` are the declared
    dimensions, (fixed size, None) or (None, value reference of a structural parameter);
    ``shape`` the resolved one (``()`` for a scalar)."""

    name: str
    vr: int
    causality: str
    type: str
    unit: str = ""
    description: str = ""
    dependencies: list[str] | None = None  # outputs: inputs they depend on (None = all)
    variability: str = ""
    start: object = None  # the declared start value as text, if any
    dims: list[tuple[int | None, int | None]] = field(default_factory=list)
    shape: tuple[int, ...] = ()
    items: dict[str, int] = field(default_factory=dict)  # Enumeration: item name -> value

    @property
    def fmi_type(self) -> FmiType:
        return TYPES[self.type]

    @property
    def size(self) -> int:
        """Elements: 1 for a scalar."""
        return math.prod(self.shape)

    @property
    def slots(self) -> int:
        """Bus slots the value takes."""
        return self.size * self.fmi_type.width

    def label(self) -> str:
        """``Float64``, ``Float64[3x3]``: the type as messages name it."""
        return f"{self.type}[{'x'.join(map(str, self.shape))}]" if self.dims else self.type


#: id(md) -> (md, its variables): many instances of one FMU share one reading
_READ: dict[int, tuple[object, dict[str, VarInfo]]] = {}


def from_model_description(md) -> dict[str, VarInfo]:
    """Every variable of an fmpy ``ModelDescription`` (Clock variables are refused on load); arrays
    are copies per call, as each instance resolves their shape from its own parameters."""
    read = _READ.get(id(md))
    if read is None or read[0] is not md:
        read = _READ[id(md)] = (md, _read(md))
    return {name: replace(v) if v.dims else v for name, v in read[1].items()}


def _read(md) -> dict[str, VarInfo]:
    deps = {
        u.variable.name: [d.name for d in u.dependencies] if u.dependencies is not None else None for u in md.outputs
    }
    out = {}
    for v in md.modelVariables:
        vtype = FMI2_NAMES.get(v.type, v.type) if md.fmiVersion in ("1.0", "2.0") else v.type
        if vtype not in TYPES:
            continue
        items = (
            {i.name: int(i.value) for i in v.declaredType.items}
            if v.declaredType is not None and getattr(v.declaredType, "items", None)
            else {}
        )
        dims = [
            (int(d.start) if d.start is not None else None, d.valueReference if d.start is None else None)
            for d in getattr(v, "dimensions", None) or []
        ]
        out[v.name] = VarInfo(
            v.name,
            v.valueReference,
            v.causality or "local",
            vtype,
            v.unit or "",
            v.description or "",
            deps.get(v.name),
            v.variability or "",
            v.start,
            dims,
            tuple(getattr(v, "shape", None) or ()),
            items,
        )
    return out


def start_value(var: VarInfo):
    """The declared start value as a Python value (lists for arrays), or None."""
    if var.start is None:
        return None
    parts = var.start.split() if var.dims and var.type not in ("String", "Binary") else [var.start]
    values = [_parse_start(var, p) for p in parts]
    return values if var.dims else values[0]


def _parse_start(var: VarInfo, text: str):
    kind = var.fmi_type.kind
    if kind == "float":
        return float(text)
    if kind == "int":
        return int(text)
    if kind == "bool":
        return text.strip() in ("true", "1")
    return bytes.fromhex(text) if kind == "binary" else text


def resolve_shapes(variables: dict[str, VarInfo], values: dict[str, object], where: str) -> None:
    """The shape of every array from its fixed dimensions and the structural parameters it
    refers to: their scenario value (``values``), else their start value."""
    by_vr = {v.vr: v for v in variables.values() if v.causality == "structuralParameter"}
    for var in variables.values():
        if not var.dims:
            continue
        shape = []
        for size, vr in var.dims:
            if size is None:
                param = by_vr.get(vr)
                value = None if param is None else values.get(param.name, start_value(param))
                if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                    raise UserError(
                        f"{where}: the dimension of {var.name} refers to value reference {vr}, "
                        f"which is not a structural parameter with a size (got {value!r})"
                    )
                size = value
            shape.append(size)
        var.shape = tuple(shape)


def coerce(var: VarInfo, value, where: str):
    """A scenario value for ``var`` as the Python value the slave sets (a flat list for an
    array); UserError names ``where``, the variable and its type."""
    if var.dims:
        flat = _flatten(var, value, where)
        return [_scalar(var, v, f"{where}[{i}]") for i, v in enumerate(flat)]
    if isinstance(value, list):
        raise UserError(f"{where}: {var.name} is a {var.type} scalar, got a list")
    return _scalar(var, value, where)


def _flatten(var: VarInfo, value, where: str) -> list:
    """Flat row-major elements of a TOML array given flat or nested as the variable's shape."""
    if not isinstance(value, list):
        raise UserError(f"{where}: {var.name} is an array ({var.label()}), expected a list, got {value!r}")
    if any(isinstance(v, list) for v in value):
        flat, shape, level = [], [], [value]
        while level and all(isinstance(v, list) for v in level):
            shape.append(len(level[0]) if level else 0)
            if any(len(v) != shape[-1] for v in level):
                raise UserError(f"{where}: {var.name}: the nested lists are ragged")
            level = [x for v in level for x in v]
        flat = level
        if tuple(shape) != var.shape:
            raise UserError(f"{where}: {var.name} has shape {list(var.shape)}, got nested lists of shape {shape}")
    else:
        flat = value
    if len(flat) != var.size:
        raise UserError(f"{where}: {var.name} ({var.label()}) has {var.size} elements, got {len(flat)}")
    return flat


def _scalar(var: VarInfo, value, where: str):
    t = var.fmi_type
    if t.kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise UserError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if var.type == "Enumeration" and isinstance(value, str) and value in var.items:
        return var.items[value]
    if t.kind == "int":
        return _integer(var, value, where)
    if t.kind == "bool":
        if not isinstance(value, bool):
            raise UserError(f"{where}: {var.name} is a Boolean, expected true or false, got {value!r}")
        return value
    if not isinstance(value, str):
        raise UserError(f"{where}: {var.name} is a {var.type}, expected a string, got {value!r}")
    if t.kind == "binary":
        try:
            return bytes.fromhex(value)
        except ValueError:
            raise UserError(
                f'{where}: {var.name} is a Binary, expected its bytes as a hex string ("666f6f"), got {value!r}'
            ) from None
    return value


def _integer(var: VarInfo, value, where: str) -> int:
    t = var.fmi_type
    if isinstance(value, bool) or not isinstance(value, int | float):
        names = f" or one of {', '.join(map(repr, var.items))}" if var.items else ""
        raise UserError(f"{where}: {var.name} is an {var.type}, expected an integer{names}, got {value!r}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise UserError(f"{where}: {var.name} is an integer parameter, got {value!r}")
    number = int(value)
    if not t.lo <= number <= t.hi:
        raise UserError(f"{where}: {var.name} is an {var.type}: {number} is out of range ({t.lo}..{t.hi})")
    if var.items and number not in var.items.values():
        raise UserError(
            f"{where}: {var.name}: {number} is not an item of its enumeration "
            f"({', '.join(f'{k} = {v}' for k, v in var.items.items())})"
        )
    return number


def connectable(source: VarInfo, target: VarInfo) -> bool:
    """Equal types, or a number widened into a float (element types; shapes are checked apart)."""
    return source.type == target.type or source.type in WIDENS_INTO.get(target.type, ())


def toml_value(value, where: str):
    """A parameter value as TOML gives it: a finite number, a boolean, a string or a (nested)
    list of them (checked against the variable later)."""
    if isinstance(value, list):
        return [toml_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, bool | str):
        return value
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise UserError(f"{where}: expected a finite number, got {value!r}")
        return value
    raise UserError(f"{where}: expected a number, true/false, a string or a list, got {value!r}")
