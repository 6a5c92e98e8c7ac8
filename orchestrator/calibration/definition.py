"""Calibration files (``data/calibrations/*.toml``; the format in the README, "Calibrating the
twin from measured data"), read and checked field by field: the data (CSV or MCAP) and the
scenario that may ``generate`` it, the model (``model`` or ``fmu``), its ``inputs`` and
``outputs`` mapped to data columns, the fit ``window`` and ``step``, ``fixed`` parameters,
``initial`` states (``estimate_initial``: fitted too) and the fitted ``[parameters]``. Optional:
``fmi_version`` (2), ``tolerance``, ``condition_limit`` (1e3) and ``relative_stderr_limit``
(0.2), the thresholds above which the data is reported as not determining parameters. Paths are
relative to the file. Errors name the file and the field.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.definitions import Shipped
from orchestrator.errors import UserError
from orchestrator.fields import check_keys, number, positive, read_toml, string, string_list, table, window
from orchestrator.paths import DATA_DIR

SHIPPED = Shipped("calibration", DATA_DIR / "calibrations", others="-data")  # NAME-data.toml: its data's scenario
CONDITION_LIMIT = 1e3
RELATIVE_STDERR_LIMIT = 0.2
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_TOP = {
    "name",
    "description",
    "data",
    "generate",
    "model",
    "fmu",
    "fmi_version",
    "inputs",
    "outputs",
    "window",
    "step",
    "fixed",
    "initial",
    "estimate_initial",
    "parameters",
    "tolerance",
    "condition_limit",
    "relative_stderr_limit",
}


@dataclass
class Parameter:
    name: str
    start: float
    low: float
    high: float


@dataclass
class Output:
    name: str  # the model's output
    column: str  # the data column it is compared with
    scale: float = 1.0  # residuals are divided by it


@dataclass
class Calibration:
    name: str
    path: Path
    data: Path
    window: tuple[float, float]
    inputs: dict[str, str]  # model input -> data column
    outputs: list[Output]
    parameters: list[Parameter]
    model: str | None = None
    fmu: Path | None = None
    fmi_version: int = 2
    step: float = 1e-3
    description: str = ""
    generate: Path | None = None
    fixed: dict[str, float] = field(default_factory=dict)
    initial: dict[str, str | float] = field(default_factory=dict)  # state -> data column or value
    estimate_initial: list[str] = field(default_factory=list)
    tolerance: float | None = None
    condition_limit: float = CONDITION_LIMIT
    relative_stderr_limit: float = RELATIVE_STDERR_LIMIT

    def columns(self) -> dict[str, str]:
        """Every data column used -> the first field that names it."""
        used: dict[str, str] = {}
        for column, where in [
            *((c, f"inputs.{n}") for n, c in self.inputs.items()),
            *((o.column, f"outputs.{o.name}") for o in self.outputs),
            *((c, f"initial.{n}") for n, c in self.initial.items() if isinstance(c, str)),
        ]:
            used.setdefault(column, where)
        return used


def load(spec: str | Path) -> Calibration:
    """A calibration by name (data/calibrations/NAME.toml) or path; UserError names the file and field."""
    path = SHIPPED.find(spec)
    data, _ = read_toml(path, "calibration")
    try:
        return _calibration(data, path.resolve())
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


def _calibration(data: dict, path: Path) -> Calibration:
    check_keys(data, _TOP, "top level")
    name = string(data, "name", "top level", path.stem) or path.stem
    if not _NAME.match(name):
        raise UserError(f"name: {name!r} cannot be a file name")
    base = path.parent
    if ("model" in data) == ("fmu" in data):
        raise UserError("top level: give exactly one of 'model' (a model name) or 'fmu' (a path)")
    cal = Calibration(
        name=name,
        path=path,
        data=(base / string(data, "data", "top level")).resolve(),
        window=window(data.get("window", [0.0, math.inf]), "window"),
        inputs=_columns(data.get("inputs", {}), "inputs"),
        outputs=_outputs(data.get("outputs"), "outputs"),
        parameters=_parameters(data.get("parameters"), "parameters"),
        description=string(data, "description", "top level", ""),
    )
    if "model" in data:
        cal.model = string(data, "model", "top level")
    else:
        cal.fmu = (base / string(data, "fmu", "top level")).resolve()
    if "generate" in data:
        cal.generate = (base / string(data, "generate", "top level")).resolve()
    cal.fmi_version = data.get("fmi_version", 2)
    if cal.fmi_version not in (2, 3):
        raise UserError(f"fmi_version: expected 2 or 3, got {cal.fmi_version!r}")
    cal.step = positive(data.get("step", 1e-3), "step")
    if "tolerance" in data:
        cal.tolerance = positive(data["tolerance"], "tolerance", "a positive tolerance")
    cal.condition_limit = positive(data.get("condition_limit", CONDITION_LIMIT), "condition_limit", "a number > 1")
    cal.relative_stderr_limit = positive(
        data.get("relative_stderr_limit", RELATIVE_STDERR_LIMIT), "relative_stderr_limit", "a positive fraction"
    )
    cal.fixed = {k: float(number(v, f"fixed.{k}")) for k, v in table(data.get("fixed", {}), "fixed").items()}
    cal.initial = {
        k: v if isinstance(v, str) else float(number(v, f"initial.{k}"))
        for k, v in table(data.get("initial", {}), "initial").items()
    }
    cal.estimate_initial = string_list(data.get("estimate_initial", []), "estimate_initial", "state names")
    for state in cal.estimate_initial:
        if state not in cal.initial:
            raise UserError(f"estimate_initial: {state!r} needs a starting value in 'initial'")
    _check_overlaps(cal)
    return cal


def _columns(value, where: str) -> dict[str, str]:
    spec = table(value, where)
    for key, column in spec.items():
        if not isinstance(column, str) or not column:
            raise UserError(f"{where}.{key}: expected a data column name, got {column!r}")
    return dict(spec)


def _outputs(value, where: str) -> list[Output]:
    if not isinstance(value, dict) or not value:
        raise UserError(f'{where}: name at least one model output and its data column ({{ x1 = "y" }})')
    out = []
    for key, spec in value.items():
        if isinstance(spec, str) and spec:
            out.append(Output(key, spec))
            continue
        if not isinstance(spec, dict):
            raise UserError(f'{where}.{key}: expected a column name or {{ column = "y", scale = 1.0 }}')
        check_keys(spec, {"column", "scale"}, f"{where}.{key}")
        out.append(
            Output(
                key,
                string(spec, "column", f"{where}.{key}"),
                positive(spec.get("scale", 1.0), f"{where}.{key}.scale", "a positive scale"),
            )
        )
    return out


def _parameters(value, where: str) -> list[Parameter]:
    if not isinstance(value, dict) or not value:
        raise UserError(
            f"{where}: a calibration fits at least one parameter ([parameters] name = "
            f"{{ start = ..., bounds = [low, high] }})"
        )
    out = []
    for key, spec in value.items():
        here = f"{where}.{key}"
        check_keys(table(spec, here), {"start", "bounds"}, here)
        if "start" not in spec:
            raise UserError(f"{here}: give the start value (start = ...)")
        start = float(number(spec["start"], f"{here}.start"))
        bounds = spec.get("bounds", [-math.inf, math.inf])
        numbers = isinstance(bounds, list) and all(
            isinstance(b, int | float) and not isinstance(b, bool) for b in bounds
        )
        if not numbers or len(bounds) != 2 or not bounds[0] < bounds[1]:
            raise UserError(f"{here}.bounds: expected [low, high] with low < high, got {bounds!r}")
        if not bounds[0] <= start <= bounds[1]:
            raise UserError(f"{here}.start: {start} is outside the bounds {bounds}")
        out.append(Parameter(key, start, float(bounds[0]), float(bounds[1])))
    return out


def _check_overlaps(cal: Calibration) -> None:
    fitted = {p.name for p in cal.parameters}
    for name in cal.fixed:
        if name in fitted:
            raise UserError(f"fixed.{name}: {name} is also a fitted parameter")
    for state in cal.initial:
        if state in fitted or state in cal.fixed:
            raise UserError(f"initial.{state}: {state} is also in 'parameters' or 'fixed'")
