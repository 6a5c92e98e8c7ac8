"""One calibration from its file to its outputs: its data generated first when it names a
``generate`` scenario and the data is missing or stale, the fit (a progress bar over the
simulations on a terminal), then ``calibration.json``, ``report.md``, the fit figure and the
calibrated twin's scenario ``<name>-twin.toml`` written into the output folder."""

from __future__ import annotations

from pathlib import Path

from orchestrator.calibration import data as measured_data
from orchestrator.calibration import figure, report
from orchestrator.calibration.data import LOG_SUFFIXES
from orchestrator.calibration.definition import Calibration
from orchestrator.calibration.fit import Fit, fit
from orchestrator.calibration.simulator import Simulator
from orchestrator.progress import counter

FIGURE = "fit.png"


def calibrate(cal: Calibration, out: Path, show_progress: bool = True) -> tuple[dict, Fit]:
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
            "simulation",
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
