"""Study definitions (``data/studies/<name>.toml``), read and checked field by field.

A study names runs (a scenario each, optional ``set`` overrides, ``stop_time`` and ``step``,
an evaluation ``window``, a ``baseline`` run whose RMS errors its own are divided by) and
figures (panels of named signals of its runs, ``columns``, a ``zoom`` inset). Scenario paths
are relative to the study file or to ``data/scenarios/``. Errors name the file and the field.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.paths import SCENARIO_DIR, STUDY_DIR
from orchestrator.studies.figures import SIGNALS, FigureSpec, Panel, excitation_spec

ORDER = ("t1-sine", "t1-square", "t2-tracking", "t2-rich", "hydro-1", "hydro-2")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass
class RunDef:
    name: str
    scenario: Path
    label: str
    window: tuple[float, float]
    sets: list[str] = field(default_factory=list)
    stop_time: float | None = None
    step: float | None = None
    baseline: str | None = None


@dataclass
class Study:
    name: str
    title: str
    paper: str
    findings: str
    path: Path
    runs: dict[str, RunDef]
    figures: list[FigureSpec]
    excitation_window: float

    def all_figures(self) -> list[FigureSpec]:
        """The study's figures and its excitation diagnostic."""
        return self.figures + [excitation_spec(self.name, list(self.runs), self.excitation_window)]


def names() -> list[str]:
    """Study names in data/studies/, the paper's order first."""
    found = sorted(p.stem for p in STUDY_DIR.glob("*.toml"))
    return [n for n in ORDER if n in found] + [n for n in found if n not in ORDER]


def _window(value, where: str) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            or math.isnan(value[0]) or math.isnan(value[1]) or not value[0] < value[1] or value[0] < 0):
        raise UserError(f"{where}: expected [start, end] in seconds with 0 <= start < end (end may be inf), "
                        f"got {value!r}")
    return float(value[0]), float(value[1])


def _keys(table: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserError(f"{where}: unknown field {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")


def _string(table: dict, key: str, where: str, default: str | None = None) -> str:
    value = table.get(key, default)
    if not isinstance(value, str) or (default is None and not value):
        raise UserError(f"{where}.{key}: expected a string, got {value!r}")
    return value


def _scenario_path(value: str, study_path: Path, where: str) -> Path:
    for base in (study_path.parent, SCENARIO_DIR):
        if (base / value).is_file():
            return (base / value).resolve()
    raise UserError(f"{where}: no scenario {value!r} next to the study or in {SCENARIO_DIR}")


def load_study(spec: str | Path) -> Study:
    """A study by name (data/studies/NAME.toml) or path; UserError names the file and field."""
    path = Path(spec)
    if path.suffix != ".toml":
        path = STUDY_DIR / f"{spec}.toml"
        if not path.is_file():
            raise UserError(f"study {spec!r}: no such study (known: {', '.join(names())}, or a .toml file)")
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such study file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: TOML syntax error: {exc}") from None
    try:
        return _study(data, path)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


def _study(data: dict, path: Path) -> Study:
    from orchestrator.cosim import scenario as sc

    _keys(data, {"name", "title", "paper", "paper_findings", "window", "excitation_window", "runs", "figures"},
          "top level")
    name = _string(data, "name", "top level", path.stem) or path.stem
    if not _NAME.match(name):
        raise UserError(f"name: {name!r} cannot be a folder name")
    window = _window(data.get("window", [0.0, math.inf]), "window")
    span = data.get("excitation_window", 1.0)
    if isinstance(span, bool) or not isinstance(span, int | float) or not 0 < span < math.inf:
        raise UserError(f"excitation_window: expected a positive duration in seconds, got {span!r}")
    runs_table = data.get("runs")
    if not isinstance(runs_table, dict) or not runs_table:
        raise UserError("runs: a study needs at least one [runs.NAME] table")
    runs: dict[str, RunDef] = {}
    for rname, spec in runs_table.items():
        where = f"runs.{rname}"
        if not isinstance(spec, dict):
            raise UserError(f"{where}: expected a table")
        if not _NAME.match(rname):
            raise UserError(f"{where}: run names are file names (letters, digits, '-', '_', '.')")
        _keys(spec, {"scenario", "label", "window", "set", "stop_time", "step", "baseline"}, where)
        run = RunDef(rname, _scenario_path(_string(spec, "scenario", where), path, f"{where}.scenario"),
                     _string(spec, "label", where, rname) or rname,
                     _window(spec["window"], f"{where}.window") if "window" in spec else window)
        sets = spec.get("set", [])
        if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
            raise UserError(f"{where}.set: expected a list of \"instance.variable=value\" strings")
        run.sets = sets
        for key in ("stop_time", "step"):
            if key in spec:
                value = spec[key]
                if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < math.inf:
                    raise UserError(f"{where}.{key}: expected a positive time in seconds, got {value!r}")
                setattr(run, key, float(value))
        try:  # the scenario and the overrides are checked now, before any run starts
            sc.apply_overrides(sc.load(run.scenario), stop_time=run.stop_time, step=run.step, sets=run.sets)
        except UserError as exc:
            raise UserError(f"{where}: {exc}") from None
        run.baseline = spec.get("baseline")
        runs[rname] = run
    for run in runs.values():
        if run.baseline is not None and (run.baseline not in runs or run.baseline == run.name):
            raise UserError(f"runs.{run.name}.baseline: {run.baseline!r} is not another run of this study")
    figures = [_figure(f, runs, f"figures[{i}]") for i, f in enumerate(_list(data.get("figures", []), "figures"))]
    files = [f.file for f in figures]
    if len(set(files)) != len(files) or "excitation-lambda-min.png" in files:
        raise UserError("figures: file names must be unique (excitation-lambda-min.png is reserved)")
    return Study(name, _string(data, "title", "top level", name) or name, _string(data, "paper", "top level", ""),
                 _string(data, "paper_findings", "top level", ""), path.resolve(), runs, figures, float(span))


def _list(value, where: str) -> list:
    if not isinstance(value, list):
        raise UserError(f"{where}: expected a list")
    return value


def _figure(spec, runs: dict[str, RunDef], where: str) -> FigureSpec:
    if not isinstance(spec, dict):
        raise UserError(f"{where}: expected a table")
    _keys(spec, {"file", "title", "panels", "columns", "zoom", "log_y"}, where)
    file = _string(spec, "file", where)
    if not file.endswith(".png") or not _NAME.match(file):
        raise UserError(f"{where}.file: expected a plain file name ending in .png, got {file!r}")
    panels = []
    for j, p in enumerate(_list(spec.get("panels"), f"{where}.panels")):
        pw = f"{where}.panels[{j}]"
        if not isinstance(p, dict):
            raise UserError(f"{pw}: expected {{ signal = ..., runs = [...] }}")
        _keys(p, {"signal", "runs"}, pw)
        sig = _string(p, "signal", pw)
        if sig not in SIGNALS:
            raise UserError(f"{pw}.signal: unknown signal {sig!r} (known: {', '.join(SIGNALS)})")
        pruns = _list(p.get("runs"), f"{pw}.runs")
        for r in pruns:
            if r not in runs:
                raise UserError(f"{pw}.runs: {r!r} is not a run of this study (runs: {', '.join(runs)})")
        if not pruns:
            raise UserError(f"{pw}.runs: name at least one run")
        panels.append(Panel(sig, list(pruns)))
    if not panels:
        raise UserError(f"{where}.panels: a figure needs at least one panel")
    columns = spec.get("columns", 1)
    if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
        raise UserError(f"{where}.columns: expected a positive integer, got {columns!r}")
    zoom = _window(spec["zoom"], f"{where}.zoom") if "zoom" in spec else None
    log_y = spec.get("log_y", False)
    if not isinstance(log_y, bool):
        raise UserError(f"{where}.log_y: expected true or false")
    return FigureSpec(file, _string(spec, "title", where, file) or file, panels, columns, zoom, log_y)
