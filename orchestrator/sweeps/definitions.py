"""Sweep files (``data/sweeps/<name>.toml``), read and checked field by field.

A sweep compares arms (a scenario each, with fixed ``set`` overrides) over a full-factorial
``[grid]`` and/or a seeded ``[sample]`` of swept names, each point repeated for every noise
seed. A swept name is ``instance.variable`` (a parameter or an unconnected input) or a
``[scales]`` factor that multiplies several parameters at once. This module checks the file's
form; ``orchestrator.sweeps.probe`` then checks every name against the arms' models. Errors
name the file and the field; the format's reference is data/sweeps/README.md.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.definitions import Shipped
from orchestrator.errors import UserError
from orchestrator.fields import (
    check_keys,
    number,
    positive,
    read_toml,
    string,
    string_list,
    table,
    window,
)
from orchestrator.paths import DATA_DIR, SCENARIO_DIR

if TYPE_CHECKING:
    from orchestrator.cosim.run.state import SavedState

SHIPPED = Shipped("sweep", DATA_DIR / "sweeps")
METHODS = ("random", "lhs", "sobol")
#: the runs a sweep may have: the client holds every row (about 1.7 KB) for the report at the end
MAX_RUNS = 2_000_000
STEP_TIMEOUT = 60.0  # seconds of wall time one FMI call of a run may take before the run is hung
DISTRIBUTIONS = ("uniform", "loguniform", "normal")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_VARIABLE = re.compile(r"^[A-Za-z_]\w*\.\S+$")
_SCALE = re.compile(r"^[A-Za-z_]\w*$")


@dataclass
class Distribution:
    """A sampled name: ``uniform`` [a, b], ``loguniform`` [a, b] or ``normal`` [mean, sd]."""

    name: str
    kind: str
    a: float
    b: float


@dataclass
class Sample:
    n: int
    method: str
    seed: int
    distributions: list[Distribution]


@dataclass
class Arm:
    name: str
    label: str
    scenario: Path
    sets: dict[str, float]
    grid: dict[str, list[float]]  # the sweep's [grid] with the arm's own on top
    sample: Sample | None
    stop_time: float | None
    step: float | None
    window: tuple[float, float]
    excitation_window: float
    from_state: SavedState | None = None  # every run continues this state (``cosim.run.state``)

    @property
    def names(self) -> list[str]:
        """The arm's swept names: grid, then sample."""
        sampled = [d.name for d in self.sample.distributions] if self.sample else []
        return list(self.grid) + sampled


@dataclass
class Sweep:
    name: str
    description: str
    path: Path
    text: str
    seeds: list[int]
    seed_parameters: list[str] | None  # None: every instance parameter named ``seed``
    metrics: list[str] | None  # None: every metric that applies to an arm
    scales: dict[str, list[str]]
    arms: dict[str, Arm]
    probes: dict = field(default_factory=dict)  # arm -> probe.ArmModel, filled by probe.check
    step_timeout: float = STEP_TIMEOUT  # seconds one FMI call may take: longer, the run is hung

    @property
    def names(self) -> list[str]:
        """Every swept name, in order of first appearance over the arms."""
        return list(dict.fromkeys(n for arm in self.arms.values() for n in arm.names))


def load(spec: str | Path) -> Sweep:
    """A sweep by name (data/sweeps/NAME.toml) or path, checked field by field (``probe.check``
    then checks it against the models)."""
    path = SHIPPED.find(spec)
    data, text = read_toml(path, "sweep")
    try:
        return _sweep(data, path, text)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


_TOP = {
    "name",
    "description",
    "stop_time",
    "step",
    "window",
    "excitation_window",
    "seeds",
    "seed_parameters",
    "metrics",
    "step_timeout",
    "scales",
    "arms",
    "grid",
    "sample",
    "from_state",
}
_ARM = {"scenario", "label", "set", "stop_time", "step", "window", "excitation_window", "grid", "sample", "from_state"}


def _sweep(data: dict, path: Path, text: str) -> Sweep:
    check_keys(data, _TOP, "top level")
    name = string(data, "name", "top level", path.stem) or path.stem
    if not _NAME.match(name):
        raise UserError(f"name: {name!r} cannot be a folder name (letters, digits, '-', '_', '.')")
    defaults = {
        "stop_time": _optional_time(data, "stop_time", ""),
        "step": _optional_time(data, "step", ""),
        "window": window(data.get("window", [0.0, math.inf]), "window"),
        "excitation_window": positive(
            data.get("excitation_window", 1.0), "excitation_window", "a positive duration in seconds"
        ),
        "from_state": string(data, "from_state", "top level") if "from_state" in data else None,
    }
    scales = {}
    for key, members in table(data.get("scales", {}), "scales").items():
        if not _SCALE.match(key):
            raise UserError(f"scales.{key}: a scale's name is an identifier (no '.')")
        scales[key] = string_list(members, f"scales.{key}", '"instance.parameter" names')
        if not scales[key]:
            raise UserError(f"scales.{key}: name at least one parameter")
        for member in scales[key]:
            _variable_name(member, f"scales.{key}")
    grid = _grid(data["grid"], "grid", scales) if "grid" in data else {}
    sample = _sample(data["sample"], "sample", scales) if "sample" in data else None
    arms_table = table(data.get("arms", {}), "arms")
    if not arms_table:
        raise UserError("arms: a sweep needs at least one [arms.NAME] table")
    arms = {arm: _arm(arm, spec, path, grid, sample, scales, defaults) for arm, spec in arms_table.items()}
    seeds = _seeds(data.get("seeds", 1))
    _check_size(arms, seeds)
    seed_parameters = None
    if "seed_parameters" in data:
        seed_parameters = string_list(data["seed_parameters"], "seed_parameters", '"instance.parameter" names')
        for member in seed_parameters:
            _variable_name(member, "seed_parameters")
    metrics = None
    if "metrics" in data:
        metrics = string_list(data["metrics"], "metrics", "metric names")
        if not metrics or len(set(metrics)) != len(metrics):
            raise UserError("metrics: expected a non-empty list of distinct metric names")
    return Sweep(
        name,
        string(data, "description", "top level", ""),
        path.resolve(),
        text,
        seeds,
        seed_parameters,
        metrics,
        scales,
        arms,
        step_timeout=positive(data.get("step_timeout", STEP_TIMEOUT), "step_timeout", "a positive duration in seconds"),
    )


def _optional_time(spec: dict, key: str, where: str) -> float | None:
    return positive(spec[key], f"{where}{key}") if key in spec else None


def _seeds(value) -> list[int]:
    """``seeds = n`` (1..n) or a list of distinct integers."""
    if isinstance(value, list):
        seeds = [number(v, f"seeds[{i}]", integer=True) for i, v in enumerate(value)]
        if not seeds or len(set(seeds)) != len(seeds):
            raise UserError(f"seeds: expected a non-empty list of distinct integers, got {value!r}")
        return seeds
    n = number(value, "seeds", integer=True)
    if n < 1:
        raise UserError(f"seeds: expected at least 1 (seeds 1..n) or a list, got {value!r}")
    _at_most(n, "seeds")
    return list(range(1, n + 1))


def _at_most(n: int, where: str) -> None:
    if n > MAX_RUNS:
        raise UserError(f"{where}: {n:,} is more runs than a sweep may have ({MAX_RUNS:,}); split the sweep")


def runs(arm: Arm, seeds: list[int]) -> int:
    """How many runs an arm has: its grid points x its sampled points x the seeds."""
    return math.prod(len(v) for v in arm.grid.values()) * (arm.sample.n if arm.sample else 1) * len(seeds)


def _check_size(arms: dict[str, Arm], seeds: list[int]) -> None:
    """The design's size, from the axes' lengths alone (before any point is made)."""
    total = 0
    for arm in arms.values():
        n = runs(arm, seeds)
        total += n
        if n > MAX_RUNS:
            sizes = [f"{len(v):,}" for v in arm.grid.values()] + ([f"{arm.sample.n:,} sampled"] if arm.sample else [])
            raise UserError(
                f"arms.{arm.name}: {' x '.join(sizes + [f'{len(seeds):,} seeds'])} = {n:,} runs, more than a "
                f"sweep may have ({MAX_RUNS:,}); split the sweep"
            )
    if total > MAX_RUNS:
        raise UserError(f"arms: {total:,} runs in all, more than a sweep may have ({MAX_RUNS:,}); split the sweep")


def _variable_name(name: str, where: str) -> None:
    if not _VARIABLE.match(name):
        raise UserError(f'{where}: {name!r} is not an "instance.variable" name')


def _swept_name(name: str, where: str, scales: dict[str, list[str]]) -> None:
    if name not in scales and not _VARIABLE.match(name):
        raise UserError(
            f'{where}: {name!r} is neither an "instance.variable" name nor a scale of [scales] '
            f"({', '.join(scales) or 'none'})"
        )


def grid_values(spec, where: str) -> list[float]:
    """A grid axis: a list of numbers, ``{ linear = [a, b], n = k }`` or ``{ log = [a, b], n = k }``."""
    if isinstance(spec, list):
        values = [float(number(v, f"{where}[{i}]")) for i, v in enumerate(spec)]
    elif isinstance(spec, dict) and len(spec) == 2 and "n" in spec and ({"linear", "log"} & set(spec)):
        kind = "log" if "log" in spec else "linear"
        ends = spec[kind]
        if (
            not isinstance(ends, list)
            or len(ends) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in ends)
        ):
            raise UserError(f"{where}.{kind}: expected [first, last], two finite numbers, got {ends!r}")
        n = number(spec["n"], f"{where}.n", integer=True)
        if n < 1:
            raise UserError(f"{where}.n: expected at least 1 value, got {n}")
        _at_most(n, f"{where}.n")
        if kind == "log" and not min(ends) > 0:
            raise UserError(f"{where}.log: a log-spaced axis needs positive ends, got {ends!r}")
        import numpy as np  # only here: reading a sweep's form needs no numpy otherwise

        space = np.geomspace if kind == "log" else np.linspace
        values = [float(v) for v in space(float(ends[0]), float(ends[1]), n)]
    else:
        raise UserError(
            f"{where}: expected a list of numbers, {{ linear = [a, b], n = k }} or "
            f"{{ log = [a, b], n = k }}, got {spec!r}"
        )
    if not values:
        raise UserError(f"{where}: an empty axis (give at least one value)")
    if len(set(values)) != len(values):
        raise UserError(f"{where}: the values repeat ({values!r})")
    return values


def _grid(spec, where: str, scales: dict[str, list[str]]) -> dict[str, list[float]]:
    axes = table(spec, where)
    if not axes:
        raise UserError(f'{where}: an empty grid (name at least one "instance.variable" with its values)')
    out = {}
    for name, values in axes.items():
        _swept_name(name, f"{where}", scales)
        out[name] = grid_values(values, f'{where}."{name}"')
    return out


def distribution(name: str, spec, where: str) -> Distribution:
    """``{ uniform = [a, b] }``, ``{ loguniform = [a, b] }`` (0 < a < b) or ``{ normal = [mean, sd] }``."""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise UserError(
            f"{where}: expected one of {{ uniform = [a, b] }}, {{ loguniform = [a, b] }}, "
            f"{{ normal = [mean, sd] }}, got {spec!r}"
        )
    kind, args = next(iter(spec.items()))
    if (
        not isinstance(args, list)
        or len(args) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in args)
    ):
        raise UserError(f"{where}.{kind}: expected two finite numbers, got {args!r}")
    a, b = float(args[0]), float(args[1])
    if kind == "normal" and not b > 0:
        raise UserError(f"{where}.normal: the standard deviation must be positive, got {b!r}")
    if kind != "normal" and not a < b:
        raise UserError(f"{where}.{kind}: expected [low, high] with low < high, got {args!r}")
    if kind == "loguniform" and not a > 0:
        raise UserError(f"{where}.loguniform: expected positive bounds, got {args!r}")
    return Distribution(name, kind, a, b)


def _sample(spec, where: str, scales: dict[str, list[str]]) -> Sample:
    spec = table(spec, where)
    n = number(spec.get("n"), f"{where}.n", integer=True) if "n" in spec else None
    if n is None or n < 1:
        raise UserError(f"{where}.n: expected the number of sampled points (at least 1)")
    _at_most(n, f"{where}.n")
    method = spec.get("method", "sobol")
    if method not in METHODS:
        raise UserError(f"{where}.method: expected one of {', '.join(METHODS)}, got {method!r}")
    seed = number(spec.get("seed", 1), f"{where}.seed", integer=True)
    dists = []
    for name, value in spec.items():
        if name in ("n", "method", "seed"):
            continue
        _swept_name(name, where, scales)
        dists.append(distribution(name, value, f'{where}."{name}"'))
    if not dists:
        raise UserError(f'{where}: name at least one "instance.variable" with its distribution')
    return Sample(n, method, seed, dists)


def scenario_path(value: str, sweep: Path, where: str) -> Path:
    """A scenario by path (relative to the sweep file or data/scenarios/) or by name in data/scenarios/."""
    candidates = [value] if value.endswith(".toml") else [f"{value}.toml", value]
    for base in (sweep.parent, SCENARIO_DIR):
        for name in candidates:
            if (base / name).is_file():
                return (base / name).resolve()
    raise UserError(f"{where}: no scenario {value!r} next to the sweep or in {SCENARIO_DIR}")


def _arm(name: str, spec, path: Path, grid: dict, sample: Sample | None, scales: dict, defaults: dict) -> Arm:
    where = f"arms.{name}"
    spec = table(spec, where)
    if not _NAME.match(name):
        raise UserError(f"{where}: arm names are file names (letters, digits, '-', '_', '.')")
    check_keys(spec, _ARM, where)
    sets = {}
    for key, value in table(spec.get("set", {}), f"{where}.set").items():
        _variable_name(key, f"{where}.set")
        sets[key] = float(number(value, f'{where}.set."{key}"'))
    own = _grid(spec["grid"], f"{where}.grid", scales) if "grid" in spec else {}
    arm = Arm(
        name=name,
        label=string(spec, "label", where, name) or name,
        scenario=scenario_path(string(spec, "scenario", where), path, f"{where}.scenario"),
        sets=sets,
        grid={**grid, **own},
        sample=_sample(spec["sample"], f"{where}.sample", scales) if "sample" in spec else sample,
        stop_time=_optional_time(spec, "stop_time", f"{where}.") or defaults["stop_time"],
        step=_optional_time(spec, "step", f"{where}.") or defaults["step"],
        window=window(spec["window"], f"{where}.window") if "window" in spec else defaults["window"],
        excitation_window=positive(
            spec["excitation_window"], f"{where}.excitation_window", "a positive duration in seconds"
        )
        if "excitation_window" in spec
        else defaults["excitation_window"],
    )
    swept = arm.names
    twice = sorted({n for n in swept if swept.count(n) > 1})
    if twice:
        raise UserError(f"{where}: {twice[0]!r} is both in the grid and in the sample")
    fixed = sorted(set(sets) & set(swept))
    if fixed:
        raise UserError(f'{where}.set."{fixed[0]}": the name is also swept')
    given = (string(spec, "from_state", where), f"{where}.from_state") if "from_state" in spec else None
    if given is None and defaults["from_state"] is not None:
        given = (defaults["from_state"], "from_state")
    if given is not None:
        from orchestrator.sweeps import from_state

        overrides = {"stop_time": arm.stop_time, "step": arm.step}
        arm.from_state = from_state.check(
            path.parent / given[0], given[1], arm.scenario, overrides, [*arm.sets, *arm.names], scales
        )
    return arm
