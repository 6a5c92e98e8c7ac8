"""Study definitions (``data/studies/<name>.toml``), read and checked field by field.

A study names runs (a scenario each, optional ``set`` overrides, ``stop_time`` and ``step``,
an evaluation ``window``, a ``baseline`` run whose RMS errors its own are divided by) and
figures (panels of named signals of its runs, ``columns``, a ``zoom`` inset). Scenario paths
are relative to the study file or to ``data/scenarios/``. ``[[prepare]]`` entries (``scenario``,
``log``, relative to the study file) name logs the runs read as input tables, generated before
the runs when missing or stale (``studies.prepare``). Errors name the file and the field.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.definitions import Shipped
from orchestrator.errors import UserError
from orchestrator.fields import check_keys, positive, read_toml, string, string_list, table, window
from orchestrator.paths import SCENARIO_DIR, STUDY_DIR

if TYPE_CHECKING:  # the figures' module plots: imported when a study's figures are read
    from orchestrator.studies.figures import FigureSpec, Panel

ORDER = ("t1-sine", "t1-square", "t2-tracking", "t2-rich", "hydro-1", "hydro-2")
SHIPPED = Shipped("study", STUDY_DIR, first=ORDER)  # the paper's order first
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
    prepare: list[tuple[Path, Path]] = field(default_factory=list)  # (scenario, the log it writes)

    def all_figures(self) -> list[FigureSpec]:
        """The study's figures and its excitation diagnostic."""
        from orchestrator.studies.figures import excitation_spec

        return self.figures + [excitation_spec(self.name, list(self.runs), self.excitation_window)]


def _scenario_path(value: str, study_path: Path, where: str) -> Path:
    for base in (study_path.parent, SCENARIO_DIR):
        if (base / value).is_file():
            return (base / value).resolve()
    raise UserError(f"{where}: no scenario {value!r} next to the study or in {SCENARIO_DIR}")


def load(spec: str | Path) -> Study:
    """A study by name (data/studies/NAME.toml) or path; UserError names the file and field."""
    path = SHIPPED.find(spec)
    data, _ = read_toml(path, "study")
    try:
        return _study(data, path)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


_TOP = {"name", "title", "paper", "paper_findings", "window", "excitation_window", "runs", "figures", "prepare"}
_RUN = {"scenario", "label", "window", "set", "stop_time", "step", "baseline"}
_FIGURE = {"file", "title", "panels", "columns", "zoom", "log_y"}


def _study(data: dict, path: Path) -> Study:
    check_keys(data, _TOP, "top level")
    name = string(data, "name", "top level", path.stem) or path.stem
    if not _NAME.match(name):
        raise UserError(f"name: {name!r} cannot be a folder name")
    default_window = window(data.get("window", [0.0, math.inf]), "window")
    span = positive(data.get("excitation_window", 1.0), "excitation_window", "a positive duration in seconds")
    runs = _runs(data.get("runs"), path, default_window)
    figures = [_figure(f, runs, f"figures[{i}]") for i, f in enumerate(_list(data.get("figures", []), "figures"))]
    files = [f.file for f in figures]
    if len(set(files)) != len(files) or "excitation-lambda-min.png" in files:
        raise UserError("figures: file names must be unique (excitation-lambda-min.png is reserved)")
    return Study(
        name,
        string(data, "title", "top level", name) or name,
        string(data, "paper", "top level", ""),
        string(data, "paper_findings", "top level", ""),
        path.resolve(),
        runs,
        figures,
        span,
        [_prepare(p, path, f"prepare[{i}]") for i, p in enumerate(_list(data.get("prepare", []), "prepare"))],
    )


def _prepare(spec, path: Path, where: str) -> tuple[Path, Path]:
    """(scenario, log) of a ``[[prepare]]`` entry, both relative to the study file."""
    check_keys(table(spec, where), {"scenario", "log"}, where)
    scenario = (path.parent / string(spec, "scenario", where)).resolve()
    if not scenario.is_file():
        raise UserError(f"{where}.scenario: no scenario {scenario}")
    return scenario, (path.parent / string(spec, "log", where)).resolve()


def _runs(tables, path: Path, default_window: tuple[float, float]) -> dict[str, RunDef]:
    """The [runs.NAME] tables, each checked with its scenario, then the baselines among them."""
    if not isinstance(tables, dict) or not tables:
        raise UserError("runs: a study needs at least one [runs.NAME] table")
    runs = {name: _run(name, spec, path, default_window) for name, spec in tables.items()}
    for run in runs.values():
        if run.baseline is not None and (run.baseline not in runs or run.baseline == run.name):
            raise UserError(f"runs.{run.name}.baseline: {run.baseline!r} is not another run of this study")
    return runs


def _run(name: str, spec, path: Path, default_window: tuple[float, float]) -> RunDef:
    from orchestrator.cosim.run import scenario as sc

    where = f"runs.{name}"
    table(spec, where)
    if not _NAME.match(name):
        raise UserError(f"{where}: run names are file names (letters, digits, '-', '_', '.')")
    check_keys(spec, _RUN, where)
    run = RunDef(
        name,
        _scenario_path(string(spec, "scenario", where), path, f"{where}.scenario"),
        string(spec, "label", where, name) or name,
        window(spec["window"], f"{where}.window") if "window" in spec else default_window,
    )
    run.sets = string_list(spec.get("set", []), f"{where}.set", '"instance.variable=value" strings')
    for key in ("stop_time", "step"):
        if key in spec:
            setattr(run, key, positive(spec[key], f"{where}.{key}"))
    try:  # the scenario and the overrides are checked now, before any run starts
        sc.apply_overrides(sc.load(run.scenario), stop_time=run.stop_time, step=run.step, sets=run.sets)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    run.baseline = spec.get("baseline")
    return run


def _list(value, where: str) -> list:
    if not isinstance(value, list):
        raise UserError(f"{where}: expected a list")
    return value


def _figure(spec, runs: dict[str, RunDef], where: str) -> FigureSpec:
    from orchestrator.studies.figures import FigureSpec

    check_keys(table(spec, where), _FIGURE, where)
    file = string(spec, "file", where)
    if not file.endswith(".png") or not _NAME.match(file):
        raise UserError(f"{where}.file: expected a plain file name ending in .png, got {file!r}")
    panels = [
        _panel(p, runs, f"{where}.panels[{j}]") for j, p in enumerate(_list(spec.get("panels"), f"{where}.panels"))
    ]
    if not panels:
        raise UserError(f"{where}.panels: a figure needs at least one panel")
    columns = spec.get("columns", 1)
    if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
        raise UserError(f"{where}.columns: expected a positive integer, got {columns!r}")
    zoom = window(spec["zoom"], f"{where}.zoom") if "zoom" in spec else None
    log_y = spec.get("log_y", False)
    if not isinstance(log_y, bool):
        raise UserError(f"{where}.log_y: expected true or false")
    return FigureSpec(file, string(spec, "title", where, file) or file, panels, columns, zoom, log_y)


def _panel(spec, runs: dict[str, RunDef], where: str) -> Panel:
    from orchestrator.studies.figures import SIGNALS, Panel

    if not isinstance(spec, dict):
        raise UserError(f"{where}: expected {{ signal = ..., runs = [...] }}")
    check_keys(spec, {"signal", "runs"}, where)
    signal = string(spec, "signal", where)
    if signal not in SIGNALS:
        raise UserError(f"{where}.signal: unknown signal {signal!r} (known: {', '.join(SIGNALS)})")
    names = _list(spec.get("runs"), f"{where}.runs")
    for name in names:
        if name not in runs:
            raise UserError(f"{where}.runs: {name!r} is not a run of this study (runs: {', '.join(runs)})")
    if not names:
        raise UserError(f"{where}.runs: name at least one run")
    return Panel(signal, list(names))
