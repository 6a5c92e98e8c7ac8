"""Statistics of a sweep's rows for its figures and report: a metric against a swept name per
arm, as the median and the 10–90 % band over the seeds and the other names.

Only completed runs enter the statistics (a diverged run's metrics describe the part before it
diverged); how many runs at each value did not complete is counted separately. A sampled name
(one value per run) is grouped into equal-count bins, each shown at its median value; a grid
name shows every value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

COMPLETED = "completed"
BINS = 8  # of a sampled name


@dataclass
class Curve:
    """One arm's metric against one name."""

    x: np.ndarray  # the value (or the bin's median value)
    median: np.ndarray
    low: np.ndarray  # 10 % quantile
    high: np.ndarray  # 90 % quantile
    runs: np.ndarray  # runs at each x
    failed: np.ndarray  # of which not completed
    binned: bool


def finite(values) -> np.ndarray:
    a = np.array([np.nan if v is None else v for v in values], dtype=float)
    return a[np.isfinite(a)]


def groups(x: np.ndarray, sampled: bool) -> tuple[list[np.ndarray], np.ndarray, bool]:
    """(index arrays, the x of each group, binned?) for the values x."""
    levels = np.unique(x)
    if not sampled or len(levels) <= BINS:
        return [np.flatnonzero(x == v) for v in levels], levels, False
    order = np.argsort(x, kind="stable")
    parts = [p for p in np.array_split(order, BINS) if len(p)]
    return parts, np.array([float(np.median(x[p])) for p in parts]), True


def curve(rows: list[dict], name: str, metric: str, sampled: bool = False) -> Curve | None:
    """The median and 10–90 % band of ``metric`` against ``name`` over ``rows`` (one arm's);
    ``sampled``: the name is sampled, not on a grid (its values are binned)."""
    rows = [r for r in rows if r.get(name) is not None]
    if not rows:
        return None
    x = np.array([r[name] for r in rows], dtype=float)
    parts, xs, binned = groups(x, sampled)
    med, low, high, runs, failed = [], [], [], [], []
    for idx in parts:
        values = finite(rows[i].get(metric) for i in idx if rows[i]["status"] == COMPLETED)
        q = np.quantile(values, [0.5, 0.1, 0.9]) if len(values) else [math.nan] * 3
        med.append(q[0])
        low.append(q[1])
        high.append(q[2])
        runs.append(len(idx))
        failed.append(sum(rows[i]["status"] != COMPLETED for i in idx))
    return Curve(xs, np.array(med), np.array(low), np.array(high), np.array(runs), np.array(failed), binned)


def cells(
    rows: list[dict], names: tuple[str, str], values: tuple[list[float], list[float]], metric: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(median over completed runs, runs, runs not completed) on a 2-D grid, [i, j] for
    values[0][i], values[1][j]."""
    shape = (len(values[0]), len(values[1]))
    med, runs, failed = np.full(shape, math.nan), np.zeros(shape, int), np.zeros(shape, int)
    where = {(a, b): (i, j) for i, a in enumerate(values[0]) for j, b in enumerate(values[1])}
    found: dict[tuple[int, int], list[float]] = {}
    for r in rows:
        ij = where.get((r.get(names[0]), r.get(names[1])))
        if ij is None:
            continue
        runs[ij] += 1
        if r["status"] != COMPLETED:
            failed[ij] += 1
        elif r.get(metric) is not None and math.isfinite(r[metric]):
            found.setdefault(ij, []).append(r[metric])
    for ij, v in found.items():
        med[ij] = float(np.median(v))
    return med, runs, failed


def overall(rows: list[dict], metric: str) -> dict[str, float]:
    """median, 10 %, 90 %, min, max of a metric over the completed rows."""
    v = finite(r.get(metric) for r in rows if r["status"] == COMPLETED)
    if not len(v):
        return dict.fromkeys(("median", "p10", "p90", "min", "max"), math.nan)
    q = np.quantile(v, [0.5, 0.1, 0.9])
    return {"median": float(q[0]), "p10": float(q[1]), "p90": float(q[2]), "min": float(v.min()), "max": float(v.max())}


def wide(values: np.ndarray, ratio: float = 100.0) -> bool:
    """Positive values whose largest is ``ratio`` times the smallest or more: shown on a log axis."""
    v = values[np.isfinite(values)]
    return len(v) > 1 and bool(np.all(v > 0)) and v.max() / v.min() >= ratio
