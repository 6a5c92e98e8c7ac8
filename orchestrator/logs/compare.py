"""Compare two logs signal by signal on their common log times.

A signal passes when max |a - b| <= atol + rtol * max |b| over the common samples: the
tolerance is relative to the signal's range, so a zero crossing does not fail a comparison
that agrees to the last digits everywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.errors import UserError
from orchestrator.logs.reader import Log


@dataclass
class SignalDiff:
    signal: str  # "instance.variable"
    samples: int
    max_abs: float
    rms: float
    max_rel: float  # max |a-b| / max(|b|) over the common samples
    worst_time: float  # where |a-b| is largest, s
    passed: bool


def common_signals(a: Log, b: Log) -> list[str]:
    out = []
    for name, topic in a.topics.items():
        if name in b.topics:
            out += [f"{name.strip('/')}.{f}" for f in topic.fields if f in b.topics[name].fields]
    return out


def compare(a: Log, b: Log, signals: list[str] | None = None, rtol: float = 1e-9,
            atol: float = 1e-12) -> list[SignalDiff]:
    """Per-signal differences; a signal passes when max |a-b| <= atol + rtol max |b|."""
    signals = signals or common_signals(a, b)
    if not signals:
        raise UserError(f"{a.path} and {b.path} have no signal in common")
    diffs = []
    for spec in signals:
        ta, va = a.signal(spec)
        tb, vb = b.signal(spec)
        _, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        if len(ia) == 0:
            raise UserError(f"{spec}: no common log times in {a.path} and {b.path}")
        x, y = va[ia], vb[ib]
        d = np.abs(x - y)
        scale = float(np.max(np.abs(y)))
        worst = int(np.argmax(d))
        diffs.append(SignalDiff(spec, len(ia), float(d[worst]), float(np.sqrt(np.mean(d * d))),
                                float(d[worst] / scale) if scale > 0 else float(d[worst]),
                                float(ta[ia][worst] / 1e9), bool(d[worst] <= atol + rtol * scale)))
    return diffs


def table(diffs: list[SignalDiff]) -> str:
    width = max(len(d.signal) for d in diffs)
    lines = [f"{'signal':<{width}}  {'samples':>8}  {'max |a-b|':>10}  {'rms a-b':>10}  {'max rel':>10}  result"]
    for d in diffs:
        verdict = "ok" if d.passed else f"ABOVE TOLERANCE (worst at t={d.worst_time:g} s)"
        lines.append(f"{d.signal:<{width}}  {d.samples:>8}  {d.max_abs:>10.3g}  {d.rms:>10.3g}  "
                     f"{d.max_rel:>10.3g}  {verdict}")
    return "\n".join(lines)


def plot(a: Log, b: Log, diffs: list[SignalDiff], path: Path, limit: int = 8) -> None:
    """Overlay of A and B and their difference, one row per signal (the worst first)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = sorted(diffs, key=lambda d: -d.max_rel)[:limit]
    fig, axes = plt.subplots(len(chosen), 2, figsize=(12, 2.4 * len(chosen)), squeeze=False)
    for row, d in zip(axes, chosen, strict=True):
        ta, va = a.signal(d.signal)
        tb, vb = b.signal(d.signal)
        unit = _unit(a, d.signal)
        row[0].plot(ta / 1e9, va, label=f"A: {a.path.name}", lw=1.2)
        row[0].plot(tb / 1e9, vb, "--", label=f"B: {b.path.name}", lw=1.0)
        row[0].set_ylabel(f"{d.signal}{unit}")
        row[0].legend(loc="upper right", fontsize=7)
        _, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        row[1].plot(ta[ia] / 1e9, va[ia] - vb[ib], lw=0.8, color="tab:red")
        row[1].set_ylabel(f"A - B{unit}")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{a.path.name} vs {b.path.name}")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _unit(log: Log, spec: str) -> str:
    inst, _, var = spec.partition(".")
    text = log.topic(inst).schema.get("properties", {}).get(var, {}).get("description", "")
    return f" [{text.rsplit('[', 1)[1]}" if "[" in text else ""
