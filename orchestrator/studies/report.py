"""Markdown of the studies: a study's report.md, the summary table of all runs, metrics.json."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from orchestrator.studies.definitions import Study
    from orchestrator.studies.figures import FigureSpec

#: metric -> (heading, description) in the order the tables show them
METRICS = {
    "rms_speed_error": ("RMS speed error", "RMS of x̂2 − x2 (ζ̂2 − x2) over the window"),
    "final_theta1_error": ("final θ̃1", "θ̂1 − θ1 at the end of the run"),
    "final_theta2_error": ("final θ̃2", "θ̂2 − θ2 at the end of the run"),
    "rms_tracking_error": ("RMS tracking error", "RMS of e1 = x1 − xd over the window [rad]"),
    "mean_tracking_error": ("mean tracking error", "mean of e1 over the window [rad] (a drift)"),
    "max_abs_u": ("max abs u", "max |u| over the window"),
    "peak_abs_u": ("peak abs u", "max |u| over the whole run"),
    "u_total_variation": ("u total variation", "Σ|Δu| per second over the window"),
    "chattering_index": (
        "chattering index",
        "power fraction above 50 Hz: control (closed loop), speed estimate (open loop)",
    ),
    "speed_chattering_index": ("speed chattering", "power fraction above 50 Hz of the speed estimate"),
    "control_chattering_index": ("control chattering", "power fraction above 50 Hz of the control"),
    "speed_error_chattering_index": ("speed error chattering", "power fraction above 50 Hz of the speed error"),
    "excitation_lambda_min": (
        "excitation λmin",
        "median λmin of (1/T)∫φφᵀ over a sliding window of T s, φ = [x̂2, tanh(ϑx̂2)]",
    ),
    "excitation_ratio": ("excitation λmin/λmax", "median λmin/λmax of the windowed ∫φφᵀ (0: collinear)"),
    "rms_x3_error": ("RMS x̃3", "RMS of x̂3 − x3 (I&I, hydro) [Pa]"),
    "rms_accel_error": ("RMS ζ̃3", "RMS of ζ̂3 − ẋ2 (SM, hydro) [m/s²]"),
    "max_abs_estimate": ("max abs estimate", "largest |observer output| over the run"),
    "rms_speed_error_ratio": ("speed error ratio", "RMS speed error over the baseline run's"),
    "rms_x3_error_ratio": ("x̃3 ratio", "RMS x̃3 over the baseline run's"),
    "rms_accel_error_ratio": ("ζ̃3 ratio", "RMS ζ̃3 over the baseline run's"),
}
SUMMARY = (
    "rms_speed_error",
    "final_theta1_error",
    "final_theta2_error",
    "rms_tracking_error",
    "max_abs_u",
    "u_total_variation",
    "chattering_index",
    "excitation_lambda_min",
)


def number(value: float | str | None) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, str):
        return value
    return f"{value:.3g}"


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def write_metrics(path: Path, study: str, runs: dict[str, dict]) -> None:
    """metrics.json as docs/cli.md#study-outputs-and-metricsjson fixes it; non-finite values are null."""
    Path(path).write_text(json.dumps(_json_safe({"study": study, "runs": runs}), indent=2) + "\n")


def metrics_table(runs: dict[str, dict], labels: dict[str, str]) -> str:
    """Metrics as rows, runs as columns (only the metrics some run has)."""
    names = list(runs)
    head = "| metric | " + " | ".join(f"`{n}` ({labels.get(n, n)})" for n in names) + " |"
    lines = [head, "|---|" + "---|" * len(names)]
    lines.append("| status | " + " | ".join(runs[n].get("status", "?") for n in names) + " |")
    lines.append(
        "| window [s] | "
        + " | ".join(f"{number(runs[n].get('window_start'))}–{number(runs[n].get('window_end'))}" for n in names)
        + " |"
    )
    for key, (heading, _) in METRICS.items():
        if any(key in runs[n] for n in names):
            lines.append(f"| {heading} | " + " | ".join(number(runs[n].get(key)) for n in names) + " |")
    return "\n".join(lines)


def summary_table(studies: dict[str, dict[str, dict]]) -> str:
    """One row per run of every study: the summary metrics."""
    head = "| study | run | status | " + " | ".join(METRICS[k][0] for k in SUMMARY) + " |"
    lines = [head, "|---|---|---|" + "---|" * len(SUMMARY)]
    for study, runs in studies.items():
        for run, m in runs.items():
            lines.append(
                f"| {study} | {run} | {m.get('status', '?')} | " + " | ".join(number(m.get(k)) for k in SUMMARY) + " |"
            )
    return "\n".join(lines)


def legend() -> str:
    """What each metric heading means."""
    return "\n".join(f"- **{h}**: {d}" for h, d in METRICS.values())


def write_report(directory: Path, study: Study, runs: dict[str, dict], figures: list[FigureSpec]) -> Path:
    """report.md of one study: what the paper reports, the runs, the metrics table, the figures."""
    labels = {name: run.label for name, run in study.runs.items()}
    parts = [
        f"# {study.name}: {study.title}",
        "",
        f"Paper: {study.paper}.",
        "",
        "**What the paper reports.** " + " ".join(study.findings.split()),
        "",
        "## Runs",
        "",
        "| run | label | scenario | status | message |",
        "|---|---|---|---|---|",
    ]
    for name, run in study.runs.items():
        m = runs.get(name, {})
        message = (m.get("message", "") or "").replace("|", "\\|")
        parts.append(f"| `{name}` | {run.label} | `{run.scenario.name}` | {m.get('status', '?')} | {message} |")
    parts += ["", "## Metrics", "", metrics_table(runs, labels), "", legend(), "", "## Figures", ""]
    for spec in figures:
        parts += [f"### {spec.title}", "", f"![{spec.title}]({spec.file})", ""]
    path = Path(directory) / "report.md"
    path.write_text("\n".join(parts))
    return path
