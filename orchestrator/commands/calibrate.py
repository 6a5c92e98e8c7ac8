"""``frictwin calibrate FILE [-o DIR]``: fit a model's parameters to measured data
(``orchestrator.calibration.calibrate``; default DIR: ``results/calibrations/<name>/``) and print
the result. Parameters the data does not determine are printed as warnings; the exit code is 0
all the same (it is a finding about the data), 2 for bad input, 130 when interrupted."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestrator.calibration.definition import SHIPPED
from orchestrator.files import output_folder
from orchestrator.paths import RESULTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        metavar="FILE",
        help=f"calibration file (.toml) or the name of a shipped one ({', '.join(SHIPPED.names())})",
    )
    parser.add_argument("-o", "--output", metavar="DIR", help="output folder (default results/calibrations/<name>/)")


def run(args: argparse.Namespace) -> int:
    output_folder(args.output)  # a folder or nothing yet (not "", a file, a FIFO)
    from orchestrator.calibration import definition, report
    from orchestrator.calibration.calibrate import FIGURE, calibrate

    cal = definition.load(args.file)
    out = Path(args.output) if args.output else RESULTS / "calibrations" / cal.name
    content, result = calibrate(cal, out)
    print("\n".join(summary(content)))
    for line in report.warnings(result):
        print(f"frictwin: warning: {line}", file=sys.stderr)
    print(f"wrote {out / 'calibration.json'}, report.md, {FIGURE}, {cal.name}-twin.toml")
    return 0


def summary(content: dict) -> list[str]:
    """The printed result: one line per parameter and initial state, then the fit's figures."""
    from orchestrator.calibration.report import _num

    width = max(len(n) for n in [*content["parameters"], *(f"initial {s}" for s in content["initial"])])
    lines = [
        f"{content['name']}: {content['model']} fitted to {content['data']} over "
        f"[{content['window'][0]:g}, {content['window'][1]:g}] s ({content['samples']} samples)"
    ]
    for name, p in content["parameters"].items():
        rel = f" ({100 * p['relative_stderr']:.2g} %)" if p["relative_stderr"] is not None else ""
        lines.append(f"  {name:<{width}} = {p['value']:.6g} ± {_num(p['stderr'])}{rel}")
    for state, s in content["initial"].items():
        how = f"± {_num(s['stderr'])} (fitted)" if s["estimated"] else "(from the data)"
        lines.append(f"  {'initial ' + state:<{width}} = {s['value']:.6g} {how}")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in content["rms_residual"].items())
    lines.append(
        f"  RMS residual {rms}; condition {_num(content['condition'])}; {content['simulations']} "
        f"simulations (nfev {content['nfev']}, njev {content['njev']}) in {content['wall_seconds']:.1f} s; "
        f"{content['message']}"
    )
    return lines
