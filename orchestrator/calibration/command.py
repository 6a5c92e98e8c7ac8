"""``frictwin calibrate FILE [-o DIR]``: fit a model's parameters to measured data.

Reads the calibration file (``definition``), generates its data first when it names a
``generate`` scenario and the data is missing or stale, fits (``fit``, a progress line per
simulation on a terminal), then writes ``DIR/calibration.json``, ``DIR/report.md``,
``DIR/fit.png`` and ``DIR/<name>-twin.toml`` (default DIR: ``results/calibrations/<name>/``).
Parameters the data does not determine are printed as warnings; the exit code is 0 all the
same (it is a finding about the data), 2 for bad input, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestrator.calibration import data as measured_data
from orchestrator.calibration import definition, figure, report
from orchestrator.calibration.data import LOG_SUFFIXES
from orchestrator.calibration.fit import Fit, fit
from orchestrator.calibration.simulator import Simulator
from orchestrator.paths import ROOT
from orchestrator.progress import counter

FIGURE = "fit.png"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``frictwin calibrate``."""
    parser.add_argument(
        "file",
        metavar="FILE",
        help=f"calibration file (.toml) or the name of a shipped one ({', '.join(definition.SHIPPED.names())})",
    )
    parser.add_argument("-o", "--output", metavar="DIR", help="output folder (default results/calibrations/<name>/)")


def calibrate(cal: definition.Calibration, out: Path, show_progress: bool = True) -> tuple[dict, Fit]:
    """Generate the data if asked, fit, write the outputs into ``out``: (calibration.json content, fit)."""
    if cal.generate is not None:
        from orchestrator.studies.prepare import ensure_log

        if ensure_log(cal.generate, cal.data, "generate"):
            print(f"generated {cal.data} from {cal.generate.name}")
    measured = measured_data.read(cal)
    sim = Simulator(cal)
    try:
        bar = counter(
            f"calibrate {cal.name}",
            "sim",
            show=show_progress,
            bar_format="{desc}: {n} simulations [{elapsed}, {rate_fmt}] {postfix}",
        )

        def progress(evaluations: int, cost: float) -> None:
            bar.update()
            bar.set_postfix_str(f"cost {cost:.4g}", refresh=False)

        try:
            result = fit(cal, measured, sim, progress)
        finally:
            bar.close()
        units = {name: v.unit for name, v in sim.slave.variables.items()}
        starts = {state: sim.initial[state] for state in cal.initial}
        model = sim.model
    finally:
        sim.close()
    out.mkdir(parents=True, exist_ok=True)
    content = report.result(cal, result, measured, model)
    report.write_json(out / "calibration.json", content)
    figure.render(out / FIGURE, cal, result, measured, units)
    twin = out / f"{cal.name}-twin.toml"
    is_log = cal.data.suffix in LOG_SUFFIXES or cal.data.read_bytes()[:5] == b"\x89MCAP"
    twin.write_text(report.twin_scenario(cal, result, measured, starts, out, is_log))
    (out / "report.md").write_text(report.markdown(content, units, FIGURE, twin.name, report.warnings(result)))
    return content, result


def summary(content: dict, units: dict[str, str] | None = None) -> list[str]:
    """The printed result: one line per parameter and initial state, then the fit's figures."""
    width = max(len(n) for n in [*content["parameters"], *(f"initial {s}" for s in content["initial"])])
    lines = [
        f"{content['name']}: {content['model']} fitted to {content['data']} over "
        f"[{content['window'][0]:g}, {content['window'][1]:g}] s ({content['samples']} samples)"
    ]
    for name, p in content["parameters"].items():
        rel = f" ({100 * p['relative_stderr']:.2g} %)" if p["relative_stderr"] is not None else ""
        lines.append(f"  {name:<{width}} = {p['value']:.6g} ± {report._num(p['stderr'])}{rel}")
    for state, s in content["initial"].items():
        how = f"± {report._num(s['stderr'])} (fitted)" if s["estimated"] else "(from the data)"
        lines.append(f"  {'initial ' + state:<{width}} = {s['value']:.6g} {how}")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in content["rms_residual"].items())
    lines.append(
        f"  RMS residual {rms}; condition {report._num(content['condition'])}; {content['simulations']} "
        f"simulations (nfev {content['nfev']}, njev {content['njev']}) in {content['wall_seconds']:.1f} s; "
        f"{content['message']}"
    )
    return lines


def command(args: argparse.Namespace) -> int:
    """``frictwin calibrate``: the exit code."""
    cal = definition.load(args.file)
    out = Path(args.output) if args.output else ROOT / "results" / "calibrations" / cal.name
    content, result = calibrate(cal, out)
    print("\n".join(summary(content)))
    for line in report.warnings(result):
        print(f"frictwin: warning: {line}", file=sys.stderr)
    print(f"wrote {out / 'calibration.json'}, report.md, {FIGURE}, {cal.name}-twin.toml")
    return 0
