"""``frictwin study NAME|all|FILE.toml [-o DIR]``: the paper's studies into ``DIR/<study>/``.

Prints the summary table of their runs, for ``all`` also written to ``DIR/summary.md``. A run
that diverges is reported as diverged: a finding, not a failure. Exit code 1 only if a run ended
in an FMU error (or was interrupted: 130).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.files import output_folder
from orchestrator.paths import RESULTS
from orchestrator.studies.definitions import ORDER, SHIPPED


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "study",
        nargs="+",
        metavar="NAME|all|FILE.toml",
        help=f"study name ({', '.join(ORDER)}), 'all', or a study definition file",
    )
    parser.add_argument("-o", "--output", metavar="DIR", help="output folder (default results/)")
    parser.add_argument(
        "--jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="worker processes (default: 2, or 1 on a single core)",
    )
    parser.add_argument(
        "--stop-time",
        type=float,
        metavar="T",
        help="cap every run at T seconds (a shortened study; windows shrink to fit)",
    )


def run(args: argparse.Namespace) -> int:
    """Run, report, print the summary; the exit code."""
    output_folder(args.output)  # a folder or nothing yet (not "", a file, a FIFO)
    from orchestrator.cosim.status import RunStatus
    from orchestrator.studies.definitions import load
    from orchestrator.studies.report import summary_table
    from orchestrator.studies.runner import run_studies

    if args.jobs < 1:
        raise UserError(f"--jobs: expected at least 1, got {args.jobs}")
    if args.stop_time is not None and not 0 < args.stop_time < math.inf:
        raise UserError(f"--stop-time: expected a positive time, got {args.stop_time!r}")
    every = "all" in args.study
    studies = [load(s) for s in (SHIPPED.names() if every else args.study)]
    out = Path(args.output) if args.output else RESULTS
    for sig in (signal.SIGINT, signal.SIGTERM):  # also when started with SIGINT ignored (a background job)
        signal.signal(sig, _stop)
    start = time.perf_counter()
    try:
        report = run_studies(studies, out, jobs=args.jobs, stop_cap=args.stop_time)
    except KeyboardInterrupt:
        for sig in (signal.SIGINT, signal.SIGTERM):  # the workers are gone: further signals change nothing
            signal.signal(sig, signal.SIG_IGN)
        raise
    elapsed = time.perf_counter() - start
    table = summary_table(report)
    print(table)
    if every:
        (out / "summary.md").write_text(
            "# Summary of the paper's studies\n\n" + table + "\n\n"
            f"{sum(len(r) for r in report.values())} runs, {elapsed:.1f} s wall time "
            f"with {args.jobs} worker(s).\n"
        )
    runs = [(st, name, m) for st, r in report.items() for name, m in r.items()]
    for st, name, m in runs:
        if m["status"] != RunStatus.COMPLETED:
            print(f"frictwin: {st}/{name} {m['status']}: {m.get('message', '')}", file=sys.stderr)
    print(
        f"{len(runs)} runs of {len(report)} studies in {elapsed:.1f} s: {out}"
        + (f" (summary: {out / 'summary.md'})" if every else "")
    )
    statuses = {m["status"] for _, _, m in runs}
    for status in (RunStatus.INTERRUPTED, RunStatus.ERROR):  # diverged runs are findings, not failures
        if status in statuses:
            return status.exit_code
    return 0


def _stop(signum, frame) -> None:
    """Ctrl-C or SIGTERM in the parent: the runner stops the workers (orchestrator.studies.runner)."""
    raise KeyboardInterrupt
