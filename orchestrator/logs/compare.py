"""Compare two logs signal by signal on their common log times, streaming both.

A signal passes when max |a - b| <= atol + rtol * max |b| (relative to the signal's range, so a
zero crossing does not fail it) *and* neither log lacks any of its samples; a signal only one log
has, a writer that did not finish or an unreadable part of a log fails the comparison. NaN equals
NaN at the same place; integers, booleans, strings and binary values must be equal. Signals are
named as ``signal_names`` says; both logs are read block by block with running statistics per
signal (``alignment``), in memory bounded by a chunk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.logs import reader, signal_names
from orchestrator.logs.alignment import Gap, Side, TopicJoin, accessors, align, pair
from orchestrator.logs.source import LogSource, seconds


@dataclass
class SignalDiff:
    signal: str  # "instance.variable"
    samples: int
    max_abs: float
    rms: float
    max_rel: float  # max |a-b| / max(|b|) over the common samples
    worst_time: float  # where |a-b| is largest, s
    passed: bool
    kind: str = "number"  # number, integer, boolean, string, ...
    only_in: str = ""  # "A" or "B" when the other log lacks the signal
    a_lacks: Gap = field(default_factory=Gap)
    b_lacks: Gap = field(default_factory=Gap)
    above: bool = False  # max |a-b| above the tolerance


class Comparison(list):
    """The per-signal differences (a list of ``SignalDiff``), with what fails the comparison as
    a whole (``problems``: unfinished or damaged logs) and what was left out (``notes``)."""

    def __init__(self, diffs: list[SignalDiff], problems: list[str], notes: list[str]) -> None:
        super().__init__(diffs)
        self.problems, self.notes = problems, notes

    @property
    def passed(self) -> bool:
        return not self.problems and all(d.passed for d in self)


def check_tolerance(name: str, value: float) -> float:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise UserError(f"--{name}: expected a finite number >= 0, got {value}")
    return float(value)


@dataclass
class _Stats:
    kind: str = "number"
    samples: int = 0
    max_abs: float = 0.0
    worst_ns: int = 0
    sumsq: float = 0.0
    scale: float = 0.0  # max |b| over finite values


def check_window(window: tuple[float, float]) -> tuple[int, int]:
    """[start, end] seconds, finite and ordered, as integer ns; UserError names --window."""
    start, end = (float(w) for w in window)
    if not (math.isfinite(start) and math.isfinite(end) and start <= end):
        raise UserError(f"--window: expected START <= END in seconds, got {start!r} {end!r}")
    return round(start * NS), round(end * NS)


def _numeric(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """|x - y| with NaN == NaN and exact integers; and max |y| over its finite values."""
    if x.dtype.kind in "iu" and y.dtype.kind in "iu":
        same = x == y
        d = np.abs(x.astype(np.float64) - y.astype(np.float64))
        d[~same & (d < 1)] = 1.0  # integers that differ differ by at least 1, whatever float64 says
        d[same] = 0.0
        return d, float(np.max(np.abs(y.astype(np.float64)))) if len(y) else 0.0
    xf, yf = x.astype(np.float64), y.astype(np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.abs(xf - yf)
    d[(xf == yf) | (np.isnan(xf) & np.isnan(yf))] = 0.0
    d[np.isnan(d)] = np.inf
    finite = np.abs(yf[np.isfinite(yf)])
    return d, float(finite.max()) if len(finite) else 0.0


def _same(p, q) -> bool:
    if isinstance(p, float) and isinstance(q, float) and math.isnan(p) and math.isnan(q):
        return True
    try:
        return bool(p == q)
    except (ValueError, TypeError):
        return False


def _differences(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float, str]:
    """(|a - b| per sample, scale, kind) for any pair of columns."""
    if x.dtype.kind == "b" and y.dtype.kind == "b":
        return (x != y).astype(np.float64), 0.0, "boolean"
    if x.dtype.kind in "fiub" and y.dtype.kind in "fiub":
        d, scale = _numeric(x, y)
        return d, scale, "integer" if x.dtype.kind in "iu" and y.dtype.kind in "iu" else "number"
    d = np.array([0.0 if _same(p, q) else 1.0 for p, q in zip(x.tolist(), y.tolist(), strict=True)])
    return d, 0.0, "string" if all(isinstance(v, str) for v in y.tolist()) else "object"


class _Collector:
    def __init__(self) -> None:
        self.stats: dict[tuple[str, str], _Stats] = {}

    def __call__(self, topic: str, name: str, x: np.ndarray, y: np.ndarray, times: np.ndarray) -> None:
        d, scale, kind = _differences(x, y)
        s = self.stats.setdefault((topic, name), _Stats(kind))
        s.kind = kind if s.samples == 0 else s.kind
        worst = int(np.argmax(d))
        if d[worst] > s.max_abs or s.samples == 0:
            s.max_abs, s.worst_ns = float(d[worst]), int(times[worst])
        with np.errstate(over="ignore"):
            s.sumsq += float(np.sum(d * d))
        s.samples += len(d)
        s.scale = max(s.scale, scale)


def _selection(sides: tuple[Side, Side], signals: list[str] | None, topics: list[str]) -> dict[str, set[str] | None]:
    """Topic -> the signal field names asked for (None: every one)."""
    if not signals:
        return dict.fromkeys(topics)
    chosen: dict[str, set[str] | None] = {}
    encodings = [s.encodings() for s in sides]
    for spec in signals:
        where = signal_names.split(spec, topics)
        if where is None:
            inst = spec.lstrip("/").partition(".")[0]
            raise UserError(
                f"{sides[0].path}, {sides[1].path}: no topic for signal {spec!r} "
                f"(no /{inst}; topics: {', '.join(topics)})"
            )
        topic, name = where
        enc = next(e[topic] for e in encodings if topic in e)
        if enc != reader.READABLE_ENCODING:
            raise reader.unreadable(topic, enc, sides[0].path if topic in encodings[0] else sides[1].path)
        specs = [s.specs(topic) for s in sides]
        known = [sp for sp in specs if sp]  # fields declared by a schema
        if (
            known
            and len(known) == sum(sp is not None for sp in specs)
            and not any(name in accessors(sp) for sp in known)
        ):
            side = sides[0] if specs[0] is not None else sides[1]
            raise UserError(f"{side.path}: topic {topic} has no field {name!r} (fields: {', '.join(known[0])})")
        chosen.setdefault(topic, set()).add(name)
    return chosen


def _log_problems(sides: tuple[Side, Side]) -> list[str]:
    out = []
    for label, side in zip("AB", sides, strict=True):
        if not side.finished:
            ends = [p.text for p in side.problems() if not p.damage and "no footer" not in p.text]
            out.append(f"{label} ({side.path}) is not finished: {side.status}" + "".join(f"; {e}" for e in ends))
        out += [f"{label} ({side.path}): {p.text}" for p in side.problems() if p.damage]
    return out


def compare(
    a: reader.Log | Path | str,
    b: reader.Log | Path | str,
    signals: list[str] | None = None,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    window: tuple[float, float] | None = None,
    common: bool = False,
) -> Comparison:
    """Per-signal differences of two logs (paths are streamed; ``Log`` objects are used as they
    are); a signal passes when max |a-b| <= atol + rtol max |b| and neither log lacks a sample
    (of those in ``window``, [start, end] seconds, when given). A signal or topic only one log
    has fails, unless ``common``: then it is listed in the notes, not compared."""
    rtol, atol = check_tolerance("rtol", rtol), check_tolerance("atol", atol)
    span = None if window is None else check_window(window)
    sides = (Side(a), Side(b))
    try:
        encodings = [s.encodings() for s in sides]
        topics = list(dict.fromkeys([*encodings[0], *encodings[1]]))
        selection = _selection(sides, signals, topics)
        notes = [
            f"not compared: {t} (message encoding {next(e[t] for e in encodings if t in e)!r}; "
            f"frictwin reads {reader.READABLE_ENCODING})"
            for t in selection
            if any(e.get(t, reader.READABLE_ENCODING) != reader.READABLE_ENCODING for e in encodings)
        ]
        readable = {
            t: w
            for t, w in selection.items()
            if all(e.get(t, reader.READABLE_ENCODING) == reader.READABLE_ENCODING for e in encodings)
        }
        collector = _Collector()
        joins = {t: TopicJoin(t, w, collector, window=span) for t, w in readable.items()}
        align(sides, joins)
        diffs = _diffs(sides, joins, collector, topics, rtol, atol)
        if common:
            notes += [f"not compared: {d.signal} (only in {d.only_in})" for d in diffs if d.only_in]
            diffs = [d for d in diffs if not d.only_in]
        if not diffs:
            why = f" ({'; '.join(notes)})" if notes else ""
            raise UserError(f"{sides[0].path} and {sides[1].path} have no signal frictwin can compare{why}")
        problems = _log_problems(sides)
        single = [
            f"{t}: only in {'A' if t in encodings[0] else 'B'}"
            for t in selection
            if t not in readable and sum(t in e for e in encodings) == 1
        ]
        problems, notes = (problems, notes + single) if common else (problems + single, notes)
        return Comparison(diffs, problems, notes)
    finally:
        for side in sides:
            side.close()


def _diffs(sides, joins, collector, topics, rtol, atol) -> list[SignalDiff]:
    diffs = []
    encodings = [s.encodings() for s in sides]
    topics = set(topics)
    for topic, join in joins.items():
        present = [topic in e for e in encodings]
        fa, fb = join.fields
        names = list(dict.fromkeys([*fa, *fb])) if join.wanted is None else sorted(join.wanted)
        for name in names:
            label = signal_names.name(topic, name, topics)
            only = "" if (name in fa and name in fb) else ("A" if name in fa else "B" if name in fb else "")
            if not only and not (name in fa or name in fb):
                raise UserError(
                    f"{sides[0].path if present[0] else sides[1].path}: topic {topic} has no "
                    f"field {name!r} (fields: {', '.join(fa or fb)})"
                )
            s = collector.stats.get((topic, name), _Stats())
            lacks = (join.lacks[0], join.lacks[1]) if not only else (Gap(), Gap())
            rms = math.sqrt(s.sumsq / s.samples) if s.samples else 0.0
            rel = s.max_abs / s.scale if s.scale > 0 else s.max_abs
            above = s.max_abs > (atol + rtol * s.scale if s.kind == "number" else 0.0)
            passed = not only and not above and not lacks[0].count and not lacks[1].count
            diffs.append(
                SignalDiff(
                    label,
                    s.samples,
                    s.max_abs,
                    rms,
                    rel,
                    s.worst_ns / NS,
                    passed,
                    s.kind,
                    only,
                    lacks[0],
                    lacks[1],
                    above,
                )
            )
    return diffs


def common_signals(a: reader.Log, b: reader.Log) -> list[str]:
    """The signals both logs have (array fields by element)."""
    topics = list(dict.fromkeys([*a.topics, *b.topics]))
    out = []
    sa, sb = Side(a), Side(b)
    for name, topic in a.topics.items():
        if name in b.topics and topic.readable and b.topics[name].readable:
            theirs = accessors(sb.specs(name))
            out += [signal_names.name(name, f, topics) for f in accessors(sa.specs(name)) if f in theirs]
    return out


def _lack(label: str, gap: Gap) -> str:
    return f"{label} LACKS {gap.count} SAMPLES (t {seconds(gap.first_ns)} .. {seconds(gap.last_ns)} s)"


def verdict(d: SignalDiff) -> str:
    """What fails a signal ("ok" when nothing does)."""
    if d.only_in:
        return f"ONLY IN {d.only_in}"
    parts = [f"ABOVE TOLERANCE (worst at t={d.worst_time:g} s)"] if d.above else []
    parts += [_lack(side, gap) for side, gap in (("A", d.a_lacks), ("B", d.b_lacks)) if gap.count]
    return "; ".join(parts) or "ok"


def table(diffs: list[SignalDiff]) -> str:
    width = max([len("signal")] + [len(d.signal) for d in diffs])
    lines = [f"{'signal':<{width}}  {'samples':>8}  {'max |a-b|':>10}  {'rms a-b':>10}  {'max rel':>10}  result"]
    for d in diffs:
        lines.append(
            f"{d.signal:<{width}}  {d.samples:>8}  {d.max_abs:>10.3g}  {d.rms:>10.3g}  {d.max_rel:>10.3g}  {verdict(d)}"
        )
    if isinstance(diffs, Comparison):
        lines += [f"note: {n}" for n in diffs.notes] + [f"FAILED: {p}" for p in diffs.problems]
    return "\n".join(lines)


def plot_files(a: Path, b: Path, diffs: list[SignalDiff], path: Path, limit: int = 8) -> None:
    """``plot`` of two log files, reading only the topics of the signals plotted."""
    topics = set()
    for p in (a, b):
        with LogSource(Path(p)) as source:
            topics |= {ch.topic for ch in source.channels.values()}
    wanted = {w[0] for d in diffs if (w := signal_names.split(d.signal, topics))}
    plot(reader.read_log(Path(a), sorted(wanted)), reader.read_log(Path(b), sorted(wanted)), diffs, path, limit)


def plot(a: reader.Log, b: reader.Log, diffs: list[SignalDiff], path: Path, limit: int = 8) -> None:
    """Overlay of A and B and their difference, one row per signal (the worst first)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = sorted(
        [d for d in diffs if d.samples and d.kind in ("number", "integer", "boolean")], key=lambda d: -d.max_rel
    )[:limit]
    if not chosen:
        raise UserError(f"--plot {path}: no numeric signal both logs have")
    fig, axes = plt.subplots(len(chosen), 2, figsize=(12, 2.4 * len(chosen)), squeeze=False)
    for row, d in zip(axes, chosen, strict=True):
        (ta, va), (tb, vb) = a.signal(d.signal), b.signal(d.signal)
        va, vb = va.astype(np.float64), vb.astype(np.float64)
        unit = _unit(a, d.signal)
        row[0].plot(ta / NS, va, label=f"A: {a.path.name}", lw=1.2)
        row[0].plot(tb / NS, vb, "--", label=f"B: {b.path.name}", lw=1.0)
        row[0].set_ylabel(f"{d.signal}{unit}")
        row[0].legend(loc="upper right", fontsize=7)
        ia, ib = pair(ta, tb)
        row[1].plot(ta[ia] / NS, va[ia] - vb[ib], lw=0.8, color="tab:red")
        row[1].set_ylabel(f"A - B{unit}")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{a.path.name} vs {b.path.name}")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _unit(log: reader.Log, spec: str) -> str:
    topic, name = signal_names.split(spec, log.topics) or ("", "")
    if name not in log.topics.get(topic, reader.Topic("", np.empty(0), {})).fields:
        name = (signal_names.element(name) or (name,))[0]
    prop = log.topics[topic].schema.get("properties", {}).get(name, {}) if topic else {}
    text = prop.get("description", "") if isinstance(prop, dict) else ""
    return f" [{text.rsplit('[', 1)[1]}" if "[" in text else ""
