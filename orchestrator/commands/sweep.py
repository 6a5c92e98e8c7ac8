"""``frictwin sweep FILE [-o DIR] [--workers N] [--scheduler ADDRESS] [--resume] [--logs none|failed|all]``.

Checks the sweep against every arm's models, runs the points on a Dask cluster, appends each
run's row to ``DIR/results.csv`` (and ``results.parquet``) as it finishes, then writes the
figures and ``report.md``. Exit code 0 when every run has its row and none ended in an FMU
error (a diverged run is a row, not a failure), 1 otherwise, 2 for a mistake in the input, 130
when interrupted (the finished runs' rows are kept; ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator.errors import UserError
from orchestrator.files import output_folder
from orchestrator.paths import RESULTS
from orchestrator.sweeps.definitions import SHIPPED

if TYPE_CHECKING:
    from orchestrator.sweeps.definitions import Sweep
    from orchestrator.sweeps.interrupts import Interrupts
    from orchestrator.sweeps.points import Point
    from orchestrator.sweeps.results import Results
    from orchestrator.sweeps.worker import Outcome

LOGS = ("none", "failed", "all")  # --logs: which runs' MCAP logs DIR/logs/ keeps


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file", metavar="FILE", help=f"sweep file (.toml) or the name of a shipped one ({', '.join(SHIPPED.names())})"
    )
    parser.add_argument("-o", "--output", metavar="DIR", help="output folder (default results/sweeps/<name>/)")
    parser.add_argument(
        "--workers", type=int, help="worker processes of the local Dask cluster (default: one per core)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing Dask cluster, e.g. tcp://host:8786, instead of a local one",
    )
    parser.add_argument("--resume", action="store_true", help="skip the runs already in DIR/results.csv")
    parser.add_argument(
        "--logs",
        choices=LOGS,
        default="none",
        help="MCAP logs to keep in DIR/logs/: none (default), failed (runs that did not complete), all",
    )


def run(args: argparse.Namespace) -> int:
    from orchestrator.sweeps.interrupts import Interrupts

    stop = Interrupts()
    with stop.installed():  # first: before any thread is started
        return _checked(args, stop)


def _checked(args: argparse.Namespace, stop: Interrupts) -> int:
    """The sweep checked (its file, its models, the cluster's address), then run in its folder."""
    output_folder(args.output)  # a folder or nothing yet (not "", a file, a FIFO)
    import pyarrow.parquet  # noqa: F401  (results.parquet is written at the end: a missing extra is said first)

    from orchestrator.sweeps import definitions, execution, folder_lock, probe
    from orchestrator.sweeps.points import check_distinct

    if args.workers is not None and args.scheduler:
        raise UserError("--workers: a cluster given by --scheduler has its own workers")
    workers = args.workers if args.workers is not None else os.cpu_count() or 1
    if workers < 1:
        raise UserError(f"--workers: expected at least 1, got {workers}")
    sweep = definitions.load(args.file)
    probe.check(sweep)
    check_distinct(sweep)
    if args.scheduler:
        execution.check_scheduler(args.scheduler)
    out = Path(args.output) if args.output else RESULTS / "sweeps" / sweep.name
    with folder_lock.held(out) as note:
        if note:
            print(f"frictwin: {note}", file=sys.stderr, flush=True)
        return _sweep(sweep, out, args, workers, stop)


def _sweep(sweep: Sweep, out: Path, args: argparse.Namespace, workers: int, stop: Interrupts) -> int:
    """The sweep in ``out``, whose lock this process holds: the rows, the report; the exit code."""
    from orchestrator.sweeps.points import count, points
    from orchestrator.sweeps.results import Results, columns
    from orchestrator.sweeps.worker import HUNG

    with stop.held():
        results = Results(out, columns(sweep.names, sweep.metrics), resume=args.resume)
        (out / "sweep.toml").write_text(sweep.text)
        total = count(sweep)
        done_before = results.locate((p.run, p.index) for p in points(sweep)) if results.rows else 0
    todo = total - done_before
    print(
        f"{sweep.name}: {total} runs in {len(sweep.arms)} arms"
        + (f", {done_before} already done" if args.resume else "")
        + (f" ({results.dropped} cut line dropped)" if results.dropped else "")
        + f"; {'cluster ' + args.scheduler if args.scheduler else f'{workers} local workers'}",
        flush=True,
    )
    tally: Counter = Counter()
    start = time.perf_counter()
    try:
        if todo:
            pending = (p for p in points(sweep) if p.run not in results.rows)
            _run(sweep, pending, todo, results, tally, out, args, workers, stop)
    except KeyboardInterrupt:
        stop.ignore()  # what follows is the end: further signals change nothing
        results.finish()
        print(
            f"frictwin: interrupted: {len(results.rank)} of {total} runs in {results.csv_path} (--resume continues)",
            file=sys.stderr,
        )
        return 130
    elapsed = time.perf_counter() - start
    stop.ignore()
    rows = results.finish()
    from orchestrator.sweeps.report import write

    report = write(sweep, rows, out, elapsed)
    statuses = Counter(r["status"] for r in rows)
    print(
        f"{len(rows)} runs ({', '.join(f'{n} {s}' for s, n in sorted(statuses.items()))}) in {elapsed:.1f} s: "
        f"{results.csv_path}, {report}"
    )
    if tally["lost"]:
        print(
            f"frictwin: {tally['lost']} runs could not be run on the cluster (no row; --resume retries them)",
            file=sys.stderr,
        )
    return 1 if tally["lost"] or statuses.get("error") or statuses.get(HUNG) else 0


def _run(
    sweep: Sweep,
    todo: Iterator[Point],
    n: int,
    results: Results,
    tally: Counter,
    out: Path,
    args: argparse.Namespace,
    workers: int,
    stop: Interrupts,
) -> None:
    """The ``n`` points on the cluster, each row added as its run ends, with a progress bar."""
    from orchestrator.progress import counter
    from orchestrator.sweeps import execution
    from orchestrator.sweeps.points import scenario_for
    from orchestrator.sweeps.worker import Scoring

    scoring = {
        name: Scoring(arm.window, arm.excitation_window, tuple(sweep.metrics), args.logs, sweep.step_timeout)
        for name, arm in sweep.arms.items()
    }
    shipment = execution.Shipment([m.scenario for m in sweep.probes.values()])
    tasks = ((scenario_for(p, sweep.probes[p.arm], sweep.scales), p, scoring[p.arm]) for p in todo)
    bar = counter(
        sweep.name,
        "run",
        n,
        smoothing=0.05,
        bar_format="{l_bar}{bar}| {n}/{total} runs [{elapsed}<{remaining}, {rate_fmt}]{postfix}",
    )

    def done(point: Point, outcome: Outcome | None, error: str) -> None:
        with stop.held():  # a row is written whole
            if outcome is None:
                tally["lost"] += 1
                bar.write(f"frictwin: {point.run}: not run: {error}", file=sys.stderr)
            else:
                results.add(outcome.row, point.index)
                tally[outcome.row["status"]] += 1
                if outcome.log is not None:
                    (out / "logs").mkdir(exist_ok=True)
                    (out / "logs" / f"{point.run}.mcap").write_bytes(outcome.log)
            bar.set_postfix_str(
                ", ".join(f"{n} {s}" for s, n in sorted(tally.items()) if s != "completed"), refresh=False
            )
            bar.update()

    try:
        with execution.client(workers, args.scheduler, stop) as c:
            execution.execute(c, tasks, n, shipment, done)
    finally:
        bar.close()
