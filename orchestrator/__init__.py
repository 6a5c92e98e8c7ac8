"""frictwin orchestrator: co-simulate scenarios of FMUs, record and compare MCAP logs.

The Python API for one run (each function imports what it needs only when called)::

    from orchestrator import load_scenario, run_scenario, read_log, compare_logs, export_ssp

    s = load_scenario("t2-tracking-ii")  # a shipped name, a TOML file or an SSP (.ssp, .ssd, folder)
    result = run_scenario(s, "t2.mcap", stop_time=10.0, sets=["controller.kv=900"])
    log = read_log("t2.mcap")  # .signal("plant.x1") -> (t_ns, x1), .topic("/plant").to_pandas()
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.definitions import Shipped
from orchestrator.paths import SCENARIO_DIR

if TYPE_CHECKING:
    from orchestrator.cosim.run.observers import Observer
    from orchestrator.cosim.run.reuse import Session
    from orchestrator.cosim.run.scenario import Scenario
    from orchestrator.logs.compare import SignalDiff
    from orchestrator.logs.memory_log import RunResult
    from orchestrator.logs.reader import Log

__all__ = ["compare_logs", "export_ssp", "load_scenario", "read_log", "run_scenario"]

SCENARIOS = Shipped(
    "scenario",
    SCENARIO_DIR,
    suffixes=(".toml", ".ssp", ".ssd"),
    paths="a .toml, .ssp or .ssd file or a folder holding SystemStructure.ssd",
    folders=True,
)


def load_scenario(spec: str | Path) -> Scenario:
    """A scenario by name (``data/scenarios/NAME.toml``), from a TOML file or from an SSP (an
    ``.ssp`` archive, an ``.ssd`` file with its files beside it, or a folder holding
    ``SystemStructure.ssd``), checked field by field."""
    from orchestrator.interop.ssp_package import is_ssp

    path = SCENARIOS.find(spec)
    if is_ssp(path):
        from orchestrator.interop.ssp_import import load

        return load(path)
    from orchestrator.cosim.run.scenario import load

    return load(path)


def run_scenario(
    scenario: Scenario | str | Path,
    log: str | Path | None = None,
    observers: list[Observer] = (),
    *,
    stop_time: float | None = None,
    step: float | None = None,
    sets: list[str] = (),
    coupling: str | None = None,
    seed: int | None = None,
    session: Session | None = None,
) -> RunResult:
    """Co-simulate a scenario (or the file at that path), recorded into ``log`` (.mcap), or
    kept in memory when ``log`` is None, with the command line's overrides. The result says how
    it ended (``Result``) and has the run's log: ``result.log`` is the ``Log`` ``read_log`` gives
    (``.topic("/plant").to_pandas()``, ``.signal("plant.x1")``). ``session``
    (``orchestrator.cosim.run.reuse.Session``): repeated runs reuse its loaded FMUs, reset."""
    from orchestrator.cosim.run.master import run
    from orchestrator.cosim.run.scenario import apply_overrides
    from orchestrator.logs.memory_log import MemoryLog, RunResult

    s = load_scenario(scenario) if isinstance(scenario, str | Path) else scenario
    apply_overrides(s, stop_time=stop_time, step=step, sets=list(sets), coupling=coupling, seed=seed)
    if log is not None:
        from orchestrator.logs.recorder import McapRecorder

        keeper = McapRecorder(Path(log))
    else:
        keeper = MemoryLog(f"<{s.name}>")
    result = run(s, [keeper, *observers], session=session)
    if isinstance(keeper, MemoryLog):
        return RunResult.of(result, memory=keeper.log() if keeper.result is not None else None)
    return RunResult.of(result, path=keeper.where)


def read_log(path: str | Path, topics: list[str] | None = None) -> Log:
    """Every message of every (or the given) topic of an MCAP log, as arrays."""
    from orchestrator.logs.reader import read_log as read

    return read(Path(path), topics)


def _log_topic(path: Path, topic: str):
    """One topic of an MCAP log for an input table (``cosim.tables``; cosim may not import logs);
    UserError for a damaged log or a missing topic, naming the topics there are."""
    from orchestrator.errors import UserError
    from orchestrator.logs.layout import topic as topic_name
    from orchestrator.logs.reader import read_log as read
    from orchestrator.logs.source import LogSource

    log = read(Path(path), [topic])
    if log.problem:  # a gap would be interpolated over: tables read whole logs only
        raise UserError(
            f"{path}: {log.problem}; a table reads complete logs only ('frictwin logs recover' "
            f"finishes an unfinished one)"
        )
    name = topic_name(topic)
    if name not in log.topics:
        with LogSource(Path(path)) as source:
            there = sorted({c.topic for c in source.channels.values()})
        raise UserError(f"{path}: no topic {name} (topics: {', '.join(there) or 'none'})")
    return log.topics[name]


def _install_log_tables() -> None:
    from orchestrator.cosim.tables.sources import register_log_reader

    register_log_reader(_log_topic)


_install_log_tables()


def compare_logs(
    a: str | Path | Log, b: str | Path | Log, signals: list[str] | None = None, rtol: float = 1e-9, atol: float = 1e-12
) -> list[SignalDiff]:
    """Signal-by-signal differences of two logs on their common times (``passed`` per signal)."""
    from orchestrator.logs.compare import compare

    return compare(*(read_log(x) if isinstance(x, str | Path) else x for x in (a, b)), signals, rtol=rtol, atol=atol)


def export_ssp(scenario: Scenario | str | Path, out: str | Path, fmi: int = 2, version: str | None = None) -> Path:
    """Write a scenario as an SSP archive (SSP 1.0 with FMI 2.0 FMUs by default, 2.0 with FMI 3.0)."""
    from orchestrator.interop.ssp_export import export

    s = load_scenario(scenario) if isinstance(scenario, str | Path) else scenario
    return export(s, Path(out), fmi=fmi, version=version)
