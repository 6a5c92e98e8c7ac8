"""Running studies: every run co-simulated into its log, its metrics, then the figures and reports.

A study (``data/studies/<name>.toml``, see ``orchestrator.studies.definitions``) lists runs
and figures. Every run is co-simulated into ``DIR/<study>/<run>.mcap``; its metrics are
computed from the log it wrote (``orchestrator.studies.metrics``); then the figures,
``metrics.json`` and ``report.md`` are written. Independent runs and figures are spread over
worker processes. A run that diverges keeps its log and is reported as diverged: a finding, not
a failure. The command line is ``orchestrator.studies.command``.
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS
from orchestrator.studies.definitions import RunDef, Study
from orchestrator.studies.figures import FigureSpec

if TYPE_CHECKING:
    from orchestrator.cosim.scenario import Scenario
    from orchestrator.studies.metrics import RunSignals


# ---------------------------------------------------------------- work done in the worker processes

def simulate(run: RunDef, mcap: Path, span: float, stop_cap: float | None = None) -> tuple[dict, RunSignals]:
    """Co-simulate one run into its log, read the log back, compute its metrics: (metrics, signals)."""
    from orchestrator.cosim import scenario
    from orchestrator.cosim.master import run as run_master
    from orchestrator.logs.reader import read_log
    from orchestrator.logs.recorder import McapRecorder
    from orchestrator.studies import metrics

    s = scenario.load(run.scenario)
    stop = _stop_time(run, s)
    if stop_cap is not None:
        stop = min(stop, stop_cap)
    scenario.apply_overrides(s, stop_time=stop, step=run.step, sets=run.sets)
    result = run_master(s, [McapRecorder(mcap)])
    sig = metrics.signals(read_log(mcap), run.name, run.label)
    values = metrics.compute(sig, run.window, span)
    if result.message:
        values["message"] = result.message
    return values, sig


def draw(spec: FigureSpec, runs: dict[str, RunSignals], directory: Path) -> Path:
    """Render one figure (in a worker)."""
    from orchestrator.studies.figures import render

    return render(spec, runs, directory)


class _Serial:
    """The executor interface, doing the work at submit time (``--jobs 1``)."""

    def submit(self, fn, *args) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # noqa: B036 - handed to the caller through the future
            if isinstance(exc, KeyboardInterrupt):
                raise
            future.set_exception(exc)
        return future

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None: ...


def _stop_time(run: RunDef, s: Scenario) -> float:
    """The run's stop time in seconds: its own, else its scenario's."""
    return run.stop_time if run.stop_time is not None else s.stop_ns / NS


def _cost(run: RunDef) -> float:
    from orchestrator.cosim import scenario

    s = scenario.load(run.scenario)
    step = run.step if run.step is not None else s.step_ns / NS
    return _stop_time(run, s) / step * len(s.instances)


def _needed(spec: FigureSpec) -> set[str]:
    keys = set()
    for p in spec.panels:
        keys |= {"x2", "x2_hat"} if p.signal == "speed" else {p.signal}
    return keys


def _figure_data(spec: FigureSpec, signals: dict[str, RunSignals]) -> dict[str, RunSignals]:
    """The runs a figure shows, each with only the series it draws (less to send to a worker)."""
    keys = _needed(spec)
    used = {n for p in spec.panels for n in p.runs}
    return {n: replace(signals[n], series={k: v for k, v in signals[n].series.items() if k in keys}) for n in used}


# ---------------------------------------------------------------- running studies

def run_studies(studies: list[Study], out: Path, jobs: int = 2, stop_cap: float | None = None,
                progress: bool = True) -> dict[str, dict[str, dict]]:
    """Run every run of the studies, then their figures and reports; metrics by study and run."""
    out = Path(out)
    for study in studies:
        (out / study.name).mkdir(parents=True, exist_ok=True)
    tasks = sorted(((st, run) for st in studies for run in st.runs.values()), key=lambda x: -_cost(x[1]))
    total = len(tasks) + sum(len(st.all_figures()) for st in studies)
    pool = ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else _Serial()
    results: dict[str, dict[str, tuple]] = {st.name: {} for st in studies}
    pending: dict[Future, tuple] = {}
    bar = tqdm(total=total, desc="study", unit="task", disable=None if progress else True, leave=False)
    try:
        for st, run in tasks:
            future = pool.submit(simulate, run, out / st.name / f"{run.name}.mcap", st.excitation_window, stop_cap)
            pending[future] = ("run", st, run.name)
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                kind, st, what = pending.pop(future)
                value = future.result()
                bar.update()
                bar.set_postfix_str(f"{st.name}/{what}", refresh=False)
                if kind != "run":
                    continue
                if value[0]["status"] == RunStatus.INTERRUPTED:  # Ctrl-C stopped the run at a step boundary
                    raise KeyboardInterrupt
                results[st.name][what] = value
                if len(results[st.name]) == len(st.runs):
                    signals = {name: sig for name, (_, sig) in results[st.name].items()}
                    for spec in st.all_figures():
                        future = pool.submit(draw, spec, _figure_data(spec, signals), out / st.name)
                        pending[future] = ("figure", st, spec.file)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        bar.close()
    pool.shutdown()
    return {st.name: _write_reports(st, {name: results[st.name][name][0] for name in st.runs}, out / st.name)
            for st in studies}


def _write_reports(study: Study, runs: dict[str, dict], directory: Path) -> dict[str, dict]:
    """The baseline ratios added to the runs' metrics, then metrics.json and report.md; the metrics."""
    from orchestrator.studies.metrics import add_baseline_ratios
    from orchestrator.studies.report import write_metrics, write_report

    for name, run in study.runs.items():
        if run.baseline:
            add_baseline_ratios(runs[name], runs[run.baseline], run.baseline)
    write_metrics(directory / "metrics.json", study.name, runs)
    write_report(directory, study, runs, study.all_figures())
    return runs
