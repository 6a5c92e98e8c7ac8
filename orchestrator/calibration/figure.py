"""The fit figure: per output, measured against simulated and the residuals, over the window and
zoomed on the second around the largest residual."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orchestrator.calibration.data import Measured  # noqa: E402
from orchestrator.calibration.definition import Calibration  # noqa: E402
from orchestrator.calibration.fit import Fit  # noqa: E402

MEASURED, SIMULATED, RESIDUAL = "#444444", "#1f77b4", "#d62728"
ZOOM = 1.0  # seconds


def _zoom(t: np.ndarray, residual: np.ndarray) -> tuple[float, float]:
    """A window of ZOOM s around the largest |residual|, inside the data."""
    centre = float(t[int(np.argmax(np.abs(residual)))])
    low = min(max(centre - ZOOM / 2, float(t[0])), max(float(t[-1]) - ZOOM, float(t[0])))
    return low, low + ZOOM


def render(path: Path, cal: Calibration, fit: Fit, measured: Measured, units: dict[str, str]) -> Path:
    """Write the PNG: two rows (signal, residual) per output, the whole window left, a zoom right."""
    t = measured.t
    rows = 2 * len(cal.outputs)
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.6 * rows), squeeze=False, gridspec_kw={"width_ratios": [3, 1]})
    for i, out in enumerate(cal.outputs):
        unit = units.get(out.name, "")
        res = fit.residuals[:, i]
        zoom = _zoom(t, res)
        inside = (t >= zoom[0]) & (t <= zoom[1])
        for j, cut in enumerate((slice(None), inside)):
            top, bottom = axes[2 * i, j], axes[2 * i + 1, j]
            top.plot(
                t[cut], measured.outputs[cut, i], color=MEASURED, lw=2.0 if j else 1.2, label=f"measured {out.column}"
            )
            top.plot(t[cut], fit.simulated[cut, i], color=SIMULATED, lw=0.9, label=f"simulated {out.name}")
            bottom.plot(t[cut], res[cut], color=RESIDUAL, lw=0.6)
            bottom.axhline(0.0, color="black", lw=0.5)
            top.set_ylabel(f"{out.name} [{unit}]")
            bottom.set_ylabel(f"residual [{unit}]")
            bottom.set_xlabel("t [s]")
            for ax in (top, bottom):
                ax.grid(alpha=0.3)
        axes[2 * i, 0].legend(loc="upper right", fontsize=8)
        axes[2 * i, 0].axvspan(*zoom, color="#ffd700", alpha=0.25, lw=0)
        axes[2 * i, 1].set_title(f"zoom {zoom[0]:.2f}–{zoom[1]:.2f} s (largest residual)", fontsize=9)
        axes[2 * i + 1, 0].set_title(
            f"residual: RMS {fit.rms_residual[out.name]:.3g} {unit}, lag-1 "
            f"autocorrelation {fit.autocorrelation[out.name]:.3f}",
            fontsize=9,
        )
    shown = ", ".join(
        f"{n} = {v:.4g}" for n, v in zip(fit.names, fit.values, strict=True) if n in {p.name for p in cal.parameters}
    )
    fig.suptitle(f"{cal.name}: {shown}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
