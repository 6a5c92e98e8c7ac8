"""PNG figures of a sweep: each metric against each swept name with the arms side by side, and a
heatmap per arm for a 2-D grid.

A curve is the median over the seeds and the other names, the shaded band the 10–90 % range;
the last panel counts the runs that did not complete (a sampled name is binned, see
``summary``). Heatmap cells are medians over seeds; a
cell with a run that did not complete is marked ×, one with no completed run is grey.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402

from orchestrator.studies.report import METRICS  # noqa: E402
from orchestrator.sweeps.definitions import Sweep  # noqa: E402
from orchestrator.sweeps.summary import cells, curve, wide  # noqa: E402

COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def heading(metric: str) -> str:
    return METRICS.get(metric, (metric,))[0]


def file_name(prefix: str, name: str) -> str:
    return f"{prefix}-{re.sub(r'[^A-Za-z0-9_.-]+', '_', name)}.png"


def by_arm(rows: list[dict], sweep: Sweep) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {arm: [] for arm in sweep.arms}
    for r in rows:
        out.setdefault(r["arm"], []).append(r)
    return out


def against(sweep: Sweep, rows: list[dict], name: str, directory: Path) -> Path:
    """Every metric against one swept name, the arms that sweep it side by side."""
    arms = by_arm(rows, sweep)
    swept = [a for a in sweep.arms.values() if name in a.names]
    n = len(sweep.metrics) + 1
    cols = 2 if n > 2 else 1
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(6.2 * cols, 2.9 * nrows), squeeze=False)
    flat = axes.ravel()
    all_x: list[float] = []
    for k, arm in enumerate(swept):
        colour = COLOURS[k % len(COLOURS)]
        for ax, metric in zip(flat, sweep.metrics, strict=False):
            c = curve(arms[arm.name], name, metric, name not in arm.grid)
            if c is None or not np.isfinite(c.median).any():
                continue
            all_x += list(c.x)
            ax.plot(c.x, c.median, "o-", color=colour, ms=3, lw=1.2, label=arm.label)
            ax.fill_between(c.x, c.low, c.high, color=colour, alpha=0.18, lw=0)
        c = curve(arms[arm.name], name, sweep.metrics[0], name not in arm.grid)
        if c is not None:
            flat[n - 1].plot(c.x, 100 * c.failed / np.maximum(c.runs, 1), "s-", color=colour, ms=3, label=arm.label)
    for ax, metric in zip(flat, [*sweep.metrics, None], strict=False):
        ax.set_title(heading(metric) if metric else "runs not completed (diverged, error) [%]", fontsize=9)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
        if all_x and wide(np.array(all_x), 20.0):
            ax.set_xscale("log")
        lines = [ln.get_ydata() for ln in ax.get_lines()]
        if metric and lines and wide(np.concatenate([np.asarray(v, float) for v in lines])):
            ax.set_yscale("log")
        ax.set_xlabel(name, fontsize=8)
    for ax in flat[n:]:
        ax.set_visible(False)
    flat[0].legend(fontsize=7)
    fig.suptitle(f"{sweep.name}: metrics against {name} (median, 10–90 % band over seeds and other names)", fontsize=10)
    _space(fig, 0.5, 0.55)
    path = directory / file_name("vs", name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def heatmap(sweep: Sweep, rows: list[dict], arm_name: str, directory: Path) -> Path:
    """One arm's 2-D grid: a panel per metric, cells the median over seeds."""
    arm = sweep.arms[arm_name]
    names = tuple(arm.grid)
    values = (arm.grid[names[0]], arm.grid[names[1]])
    arm_rows = by_arm(rows, sweep)[arm_name]
    n = len(sweep.metrics)
    cols = min(n, 3)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.9 * nrows), squeeze=False)
    for ax, metric in zip(axes.ravel(), sweep.metrics, strict=False):
        med, _, failed = cells(arm_rows, names, values, metric)
        shown = med.T  # rows: the second name, columns: the first
        norm = LogNorm() if wide(shown.ravel()) else Normalize()
        ax.set_facecolor("#bbbbbb")  # no completed run
        image = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto", cmap="viridis", norm=norm)
        fig.colorbar(image, ax=ax, shrink=0.85).ax.tick_params(labelsize=7)
        small = shown.size <= 100
        for (j, i), bad in np.ndenumerate(failed.T):
            if bad:
                ax.text(i, j, "×", ha="center", va="center", color="red", fontsize=11, fontweight="bold")
            elif small and np.isfinite(shown[j, i]):
                ax.text(
                    i,
                    j,
                    f"{shown[j, i]:.2g}",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white",
                    path_effects=[patheffects.withStroke(linewidth=1.5, foreground="black")],
                )
        ax.set_xticks(range(len(values[0])), [f"{v:.3g}" for v in values[0]], fontsize=7, rotation=45)
        ax.set_yticks(range(len(values[1])), [f"{v:.3g}" for v in values[1]], fontsize=7)
        ax.set_xlabel(names[0], fontsize=8)
        ax.set_ylabel(names[1], fontsize=8)
        ax.set_title(heading(metric), fontsize=9)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.suptitle(
        f"{sweep.name}, {arm.label}: median over seeds (× a run did not complete, grey: none did)", fontsize=10
    )
    _space(fig, 0.8, 0.5)
    path = directory / file_name("heatmap", arm_name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _space(fig, below: float, hspace: float) -> None:
    """Fixed margins in inches (tight_layout costs seconds on figures of many panels)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.75 / w, right=1 - 0.3 / w, bottom=below / h, top=1 - 0.85 / h, hspace=hspace, wspace=0.3)


def heatmap_arms(sweep: Sweep) -> list[str]:
    """The arms whose design is a 2-D grid (and no sample)."""
    return [a.name for a in sweep.arms.values() if len(a.grid) == 2 and a.sample is None]
