"""PNG figures of a study: panels of named signals of its runs, with optional zoom insets.

I&I runs are blue and SM runs red in every figure (several runs of one family in a panel
differ by line style); the true signal is black. Axes carry the units of the component
declarations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from orchestrator.cosim.status import RunStatus  # noqa: E402
from orchestrator.studies.metrics import HYDRO, II, SM, RunSignals  # noqa: E402

COLOURS = {II: "#1f77b4", SM: "#d62728"}
TRUTH = "black"
STYLES = ("-", "--", ":", "-.")
SIGNALS = (
    "x2_error",
    "theta1_error",
    "theta2_error",
    "speed",
    "e1",
    "u",
    "x3_error",
    "accel_error",
    "excitation",
    "excitation_ratio",
)
LOG_SIGNALS = ("excitation", "excitation_ratio")


@dataclass
class Panel:
    signal: str
    runs: list[str]


@dataclass
class FigureSpec:
    file: str
    title: str
    panels: list[Panel]
    columns: int = 1
    zoom: tuple[float, float] | None = None
    log_y: bool = False
    notes: list[str] = field(default_factory=list)


def pretty_unit(unit: str) -> str:
    """'N.m.s/rad' -> 'N·m·s/rad', 'm/s2' -> 'm/s²'."""
    out = unit.replace(".", "·")
    for digit, sup in (("2", "²"), ("3", "³")):
        out = out.replace(f"s{digit}", f"s{sup}").replace(f"m{digit}", f"m{sup}")
    return out


def label(run: RunSignals, signal: str) -> tuple[str, str]:
    """(quantity, unit) of a signal of a run, for the axis label."""
    hydro_sm = run.system == HYDRO and run.family == SM
    speed_hat = r"\hat{\zeta}_2" if hydro_sm else r"\hat{x}_2"  # mathtext: combining accents render badly
    names = {
        "x2_error": (f"${speed_hat} - x_2$", run.units["x2"]),
        "theta1_error": (r"$\hat{\theta}_1 - \theta_1$", run.units.get("theta1_error", "")),
        "theta2_error": (r"$\hat{\theta}_2 - \theta_2$", run.units.get("theta2_error", "")),
        "speed": (f"$x_2$, ${speed_hat}$", run.units["x2"]),
        "e1": (r"$e_1 = x_1 - x_d$", run.units["x1"]),
        "u": ("$u$", run.units["u"]),
        "x3_error": (r"$\hat{x}_3 - x_3$", run.units.get("x3", "")),
        "accel_error": (r"$\hat{\zeta}_3 - \dot{x}_2$", run.units.get("x2_dot", "")),
        "excitation": (r"$\lambda_{min}((1/T)\int\varphi\varphi^T)$", f"({pretty_unit(run.units['x2'])})², φ2 in 1"),
        "excitation_ratio": (r"$\lambda_{min}/\lambda_{max}$", ""),
    }
    return names[signal]


def _lines(run: RunSignals, signal: str, style: str) -> list[tuple[np.ndarray, np.ndarray, dict]]:
    """(t, y, plot keywords) for one run's signal; 'speed' is the truth and the estimate."""
    colour = COLOURS[run.family]
    if signal == "speed":
        return [
            (run.t, run.series["x2"], dict(color=TRUTH, lw=1.0, label="x2 (actual)")),
            (run.t, run.series["x2_hat"], dict(color=colour, lw=0.8, ls=style, label=f"estimate, {run.label}")),
        ]
    if signal not in run.series:
        return []
    y = run.series[signal]
    if signal in LOG_SIGNALS:
        y = np.where(y > 0, y, np.nan)  # log axis
    return [(run.t, y, dict(color=colour, lw=0.8, ls=style, label=run.label))]


def _zoom(ax, lines, window: tuple[float, float]) -> None:
    lo, hi = window
    inset = ax.inset_axes([0.6, 0.56, 0.38, 0.4])
    ymin, ymax = math.inf, -math.inf
    for t, y, kw in lines:
        m = (t >= lo) & (t <= hi)
        if not m.any():
            continue
        inset.plot(t[m], y[m], **kw)
        finite = y[m][np.isfinite(y[m])]
        if len(finite):
            ymin, ymax = min(ymin, finite.min()), max(ymax, finite.max())
    if not math.isfinite(ymin):
        inset.remove()
        return
    pad = 0.08 * (ymax - ymin) or 1e-12
    inset.set_xlim(lo, hi)
    inset.set_ylim(ymin - pad, ymax + pad)
    inset.tick_params(labelsize=6)
    inset.yaxis.get_offset_text().set_fontsize(6)
    inset.xaxis.set_major_locator(MaxNLocator(4))
    inset.yaxis.set_major_locator(MaxNLocator(4))
    inset.set_facecolor("white")
    ax.indicate_inset_zoom(inset, edgecolor="0.35")


def render(spec: FigureSpec, runs: dict[str, RunSignals], directory: Path) -> Path:
    """Draw one figure of a study into directory/spec.file."""
    rows = math.ceil(len(spec.panels) / spec.columns)
    fig, axes = plt.subplots(
        rows, spec.columns, figsize=(10 + 2 * (spec.columns - 1), 0.7 + 2.3 * rows), sharex=True, squeeze=False
    )
    for ax in axes.flat[len(spec.panels) :]:
        ax.set_visible(False)
    for ax, panel in zip(axes.flat, spec.panels, strict=False):
        lines, seen = [], {II: 0, SM: 0}
        quantity, unit = "", ""
        for name in panel.runs:
            run = runs[name]
            style = STYLES[seen[run.family] % len(STYLES)]
            seen[run.family] += 1
            lines += _lines(run, panel.signal, style)
            quantity, unit = label(run, panel.signal)
        for t, y, kw in lines:
            ax.plot(t, y, **kw)
        if spec.log_y or panel.signal in LOG_SIGNALS:
            ax.set_yscale("log")
        ax.set_ylabel(f"{quantity} [{pretty_unit(unit)}]" if unit else quantity, fontsize=9)
        ax.set_title(
            ", ".join(runs[n].label for n in panel.runs) if panel.signal not in LOG_SIGNALS else "",
            fontsize=9,
            loc="left",
        )
        ax.grid(True, lw=0.3, alpha=0.6)
        if len(lines) > 1:
            ax.legend(fontsize=7, loc="lower left")
        notes = [runs[n] for n in panel.runs if runs[n].status != RunStatus.COMPLETED]
        for run in notes:
            ax.text(0.01, 0.92, f"{run.label}: {run.status}", transform=ax.transAxes, fontsize=8, color="0.2")
        stop = max((float(t[-1]) for t, _, _ in lines if len(t)), default=0.0)
        if spec.zoom and lines and spec.zoom[1] <= stop + 1e-9:
            _zoom(ax, lines, spec.zoom)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=9)
    fig.suptitle(spec.title, fontsize=11)
    fig.tight_layout()
    path = Path(directory) / spec.file
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def excitation_spec(title: str, run_names: list[str], span: float) -> FigureSpec:
    """The excitation diagnostic of a study: λmin and λmin/λmax of the windowed ∫φφᵀ for every run."""
    return FigureSpec(
        file="excitation-lambda-min.png",
        title=f"{title}: excitation, eigenvalues of (1/T)∫φφᵀ over [t − T, t], T = {span:.4g} s, φ = [x̂2, tanh(ϑx̂2)]",
        panels=[Panel("excitation", list(run_names)), Panel("excitation_ratio", list(run_names))],
    )
