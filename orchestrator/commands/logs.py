"""``frictwin logs ACTION``: inspect a log (``info``), write it as CSV (``export``), finish an
unfinished one (``recover``), or make one from another tool's results (``import``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.files import output_file, output_folder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="logs_command", required=True, metavar="ACTION")
    i = actions.add_parser("info", help="summarise a log")
    i.add_argument("file")
    e = actions.add_parser("export", help="write one CSV per topic")
    e.add_argument("file")
    e.add_argument("--csv", required=True, metavar="DIR", help="output folder")
    rc = actions.add_parser("recover", help="write a finished log from a .part file whose writer never finished")
    rc.add_argument("file", help="the unfinished log (X.mcap.part)")
    rc.add_argument("-o", "--output", help="the finished log (default X.mcap; never replaced if it exists)")
    m = actions.add_parser("import", help="turn another tool's results (CSV, .npz) into an MCAP log")
    m.add_argument("files", nargs="+", help="result files (libcosim: one CSV per instance)")
    m.add_argument(
        "--format",
        required=True,
        choices=["columns", "fmpy-ssp", "libcosim", "ecos"],
        help="columns: time + instance.variable columns (CSV or .npz); fmpy-ssp: fmpy.ssp.simulate_ssp "
        "rows (stamped at the step start); libcosim: create_to_dir CSVs; ecos: add_csv_writer CSV",
    )
    m.add_argument("--step", type=float, help="the step [s] (fmpy-ssp; default: from the time column)")
    m.add_argument("-o", "--output", required=True, help="log file (.mcap)")


def run(args: argparse.Namespace) -> int:
    return {"info": _info, "export": _export, "recover": _recover, "import": _import}[args.logs_command](args)


def _info(args: argparse.Namespace) -> int:
    from orchestrator.logs.summary import info

    print(info(Path(args.file)))
    return 0


def _export(args: argparse.Namespace) -> int:
    from orchestrator.logs.csv_export import export_csv

    output_folder(args.csv, "--csv")
    files, problems, skipped = export_csv(Path(args.file), Path(args.csv))
    for path in files:
        print(path)
    for topic in skipped:
        print(f"not exported: {topic}, which frictwin cannot read")
    if problems:  # damage first; else the end of a log whose writer did not finish
        problems = sorted(problems, key=lambda p: not p.damage)
        more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
        cut = "" if problems[0].damage else "; the CSVs hold what it had written"
        print(f"frictwin: {args.file}: {problems[0].text}{more}{cut}", file=sys.stderr)
        return 1
    return 0


def _recover(args: argparse.Namespace) -> int:
    from orchestrator.logs.recovery import recover

    output_file(args.output, "-o", "log file")
    out, message = recover(Path(args.file), Path(args.output) if args.output else None)
    print(f"{out}: {message}")
    return 0


def _import(args: argparse.Namespace) -> int:
    from orchestrator.logs.importers import read_results, write_log

    output_file(args.output, "-o", "log file")
    out = Path(args.output)
    if out.suffix != ".mcap":
        raise UserError(f"-o {out}: the log must be an .mcap file")
    results = read_results([Path(f) for f in args.files], args.format, args.step)
    write_log(out, results)
    print(
        *(f"frictwin: note: {n}" for n in results.notes), sep="\n", file=sys.stderr, end="\n" if results.notes else ""
    )
    print(f"{out}: {len(results.times_ns)} samples of {len(results.values)} signals")
    return 0
