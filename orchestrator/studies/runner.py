"""The paper's studies from one command: ``frictwin study NAME|all|FILE.toml [-o DIR]``.

A study (``data/studies/<name>.toml``, see ``orchestrator.studies.definitions``) lists runs
and figures. Every run is co-simulated into ``DIR/<study>/<run>.mcap``; its metrics are
computed from the log it wrote (``orchestrator.studies.metrics``); then the figures, ``metrics.json``
and ``report.md`` are written, and for ``all`` the summary table ``DIR/summary.md``.
Independent runs and figures are spread over ``--jobs`` worker processes. A run that
diverges keeps its log and is reported as diverged: a finding, not a failure. Exit code 1
only if a run ended in an FMU error (or was interrupted: 130).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from orchestrator.errors import UserError
from orchestrator.paths import ROOT
from orchestrator.studies.definitions import ORDER, RunDef, Study, load_study, names
from orchestrator.studies.figures import FigureSpec

__all__ = ["ORDER", "RunDef", "Study", "add_arguments", "command", "load_study", "names", "run_studies", "simulate"]

if TYPE_CHECKING:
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
    stop = run.stop_time if run.stop_time is not None else s.stop_ns / scenario.NS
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


def _needed(spec: FigureSpec) -> set[str]:
    keys = set()
    for p in spec.panels:
        keys |= {"x2", "x2_hat"} if p.signal == "speed" else {p.signal}
    return keys


def _cost(run: RunDef) -> float:
    from orchestrator.cosim import scenario

    s = scenario.load(run.scenario)
    stop = run.stop_time if run.stop_time is not None else s.stop_ns / scenario.NS
    step = run.step if run.step is not None else s.step_ns / scenario.NS
    return stop / step * len(s.instances)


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
                if value[0]["status"] == "interrupted":  # Ctrl-C stopped the run at a step boundary
                    raise KeyboardInterrupt
                results[st.name][what] = value
                if len(results[st.name]) == len(st.runs):
                    for spec in st.all_figures():
                        used = {n for p in spec.panels for n in p.runs}
                        keys = _needed(spec)
                        subset = {n: replace(results[st.name][n][1], series={
                            k: v for k, v in results[st.name][n][1].series.items() if k in keys}) for n in used}
                        pending[pool.submit(draw, spec, subset, out / st.name)] = ("figure", st, spec.file)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        bar.close()
    pool.shutdown()
    from orchestrator.studies import metrics as mt
    from orchestrator.studies.report import write_metrics, write_report

    report: dict[str, dict[str, dict]] = {}
    for st in studies:
        runs = {name: results[st.name][name][0] for name in st.runs}
        for name, run in st.runs.items():
            if run.baseline:
                mt.add_baseline_ratios(runs[name], runs[run.baseline], run.baseline)
        write_metrics(out / st.name / "metrics.json", st.name, runs)
        write_report(out / st.name, st, runs, st.all_figures())
        report[st.name] = runs
    return report


# ---------------------------------------------------------------- command line

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``frictwin study``."""
    parser.add_argument("study", nargs="+", metavar="NAME|all|FILE.toml",
                        help=f"study name ({', '.join(ORDER)}), 'all', or a study definition file")
    parser.add_argument("-o", "--output", metavar="DIR", help="output folder (default results/)")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="worker processes (default: 2, or 1 on a single core)")
    parser.add_argument("--stop-time", type=float, metavar="T",
                        help="cap every run at T seconds (a shortened study; windows shrink to fit)")


def command(args: argparse.Namespace) -> int:
    """``frictwin study``: run, report, print the summary; the exit code."""
    from orchestrator.studies.report import summary_table

    if args.jobs < 1:
        raise UserError(f"--jobs: expected at least 1, got {args.jobs}")
    if args.stop_time is not None and not 0 < args.stop_time < math.inf:
        raise UserError(f"--stop-time: expected a positive time, got {args.stop_time!r}")
    every = "all" in args.study
    specs = names() if every else args.study
    studies = [load_study(s) for s in specs]
    out = Path(args.output) if args.output else ROOT / "results"
    signal.signal(signal.SIGTERM, _sigterm)
    start = time.perf_counter()
    report = run_studies(studies, out, jobs=args.jobs, stop_cap=args.stop_time)
    elapsed = time.perf_counter() - start
    table = summary_table(report)
    print(table)
    if every:
        (out / "summary.md").write_text("# Summary of the paper's studies\n\n" + table + "\n\n"
                                        f"{sum(len(r) for r in report.values())} runs, {elapsed:.1f} s wall time "
                                        f"with {args.jobs} worker(s).\n")
    runs = [(st, name, m) for st, r in report.items() for name, m in r.items()]
    for st, name, m in runs:
        if m["status"] != "completed":
            print(f"frictwin: {st}/{name} {m['status']}: {m.get('message', '')}", file=sys.stderr)
    print(f"{len(runs)} runs of {len(report)} studies in {elapsed:.1f} s: {out}"
          + (f" (summary: {out / 'summary.md'})" if every else ""))
    statuses = {m["status"] for _, _, m in runs}
    if "interrupted" in statuses:
        return 130
    return 1 if "error" in statuses else 0


def _sigterm(signum, frame) -> None:
    raise KeyboardInterrupt
