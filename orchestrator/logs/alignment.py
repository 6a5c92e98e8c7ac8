"""Two logs advanced together in log-time order, topic by topic, in bounded memory.

A ``Side`` is one log: a file streamed block by block (``orchestrator.logs.source``), or a
``Log`` already in memory (one block). ``align`` pulls blocks from the side that is behind,
buffers them per topic and hands every stretch below both sides' horizons to a ``TopicJoin``,
which pairs the samples of equal log time (the k-th message at a time in A with the k-th at
that time in B, so repeated time stamps pair in order) and counts the samples either side lacks.
Memory is bounded by about one chunk group per side, whatever the logs' lengths.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.logs import payloads, reader
from orchestrator.logs.payloads import FieldSpec
from orchestrator.logs.source import LogSource, Problem

_KEY = np.dtype([("t", "<i8"), ("k", "<i8")])


class Side:
    """One log to compare: a path (streamed) or a ``Log``."""

    def __init__(self, log: reader.Log | Path | str) -> None:
        self.log = log if isinstance(log, reader.Log) else None
        self.source = None if self.log is not None else LogSource(Path(log))
        self.path = self.log.path if self.log is not None else self.source.path
        self._by_topic: dict[str, reader.ChannelDecoder] = {}  # the first decoder of each topic
        self._encodings: dict[str, str] | None = None
        if self.source is not None:
            self.source.ensure_channels()
            self.decoders = reader.decoders(self.source)
            self._index()

    def _index(self) -> None:
        """Per topic its decoder and encoding, kept: looked up per topic and block, a scan of the
        decoders would make a log of many topics quadratic."""
        for d in self.decoders.values():
            self._by_topic.setdefault(d.topic, d)
        self._encodings = None

    def close(self) -> None:
        if self.source is not None:
            self.source.close()

    def encodings(self) -> dict[str, str]:
        """Topic -> message encoding, for every topic the log declares; ``json`` for every topic
        frictwin reads (a CDR topic of float64 fields too)."""
        if self._encodings is None:
            if self.log is not None:
                topics = self.log.topics.items()
                self._encodings = {n: reader.READABLE_ENCODING if t.readable else t.encoding for n, t in topics}
            else:
                decoders = self.decoders.values()
                self._encodings = {d.topic: reader.READABLE_ENCODING if d.readable else d.encoding for d in decoders}
        return dict(self._encodings)

    def specs(self, topic: str) -> dict[str, FieldSpec] | None:
        """The topic's fields as far as known (None: no such topic)."""
        if self.log is not None:
            if topic not in self.log.topics:
                return None
            t = self.log.topics[topic]
            return t.specs or {n: payloads.spec_of(n, c) for n, c in t.fields.items()}
        d = self._by_topic.get(topic)
        return d.fields() if d is not None else None

    def blocks(self, topics: set[str]) -> Iterator[tuple[dict[str, tuple[np.ndarray, dict]], float]]:
        """(topic -> (times, columns), horizon) in log-time order."""
        if self.log is not None:
            yield {n: (t.times_ns, t.fields) for n, t in self.log.topics.items() if n in topics}, np.inf
            return
        ids = {cid for cid, d in self.decoders.items() if d.topic in topics} if self.source.indexed else None
        for block in self.source.blocks(ids):
            out = {}
            for cid, (times, data) in block.messages.items():
                if cid not in self.decoders:
                    self.decoders.update(
                        {k: v for k, v in reader.decoders(self.source).items() if k not in self.decoders}
                    )
                    self._index()
                dec = self.decoders[cid]
                if dec.topic in topics:
                    out[dec.topic] = dec.decode(times, data)
            yield out, block.horizon

    @property
    def finished(self) -> bool:
        return self.log.finished if self.log is not None else self.source.finished

    @property
    def status(self) -> str:
        metadata = self.log.metadata if self.log is not None else self.source.metadata
        return reader.status(metadata, self.finished)

    def problems(self) -> list[Problem]:
        if self.log is not None:
            return list(self.log.problems)
        return self.source.problems + [p for d in self.decoders.values() for p in d.problems.values()]


def accessors(specs: dict[str, FieldSpec]) -> dict[str, tuple[str, int | None]]:
    """Signal field name -> (field, element or None): array fields by element (``x[1]``...),
    a scalar field whose own name looks like an element taking precedence."""
    out: dict[str, tuple[str, int | None]] = {}
    for name, spec in specs.items():
        if spec.kind == "array":
            for i, element in enumerate(spec.element_names()):
                out.setdefault(element, (name, i))
    for name, spec in specs.items():
        if spec.kind != "array":
            out[name] = (name, None)
    return out


@dataclass
class Gap:
    """Samples one side lacks: how many and the first and last of their log times."""

    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, times: np.ndarray) -> None:
        if len(times):
            self.count += len(times)
            self.first_ns = int(times[0]) if self.first_ns is None else min(self.first_ns, int(times[0]))
            self.last_ns = int(times[-1]) if self.last_ns is None else max(self.last_ns, int(times[-1]))


def _keys(times: np.ndarray) -> np.ndarray:
    """(time, occurrence) of sorted times: repeated stamps numbered 0, 1, ..."""
    keys = np.empty(len(times), dtype=_KEY)
    keys["t"] = times
    first = np.searchsorted(times, times, side="left")
    keys["k"] = np.arange(len(times)) - first
    return keys


def pair(ta: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indexes of the samples of equal log time (and occurrence) in two sorted time arrays."""
    if (len(ta) < 2 or np.all(ta[1:] > ta[:-1])) and (len(tb) < 2 or np.all(tb[1:] > tb[:-1])):
        _, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
    else:
        _, ia, ib = np.intersect1d(_keys(ta), _keys(tb), assume_unique=True, return_indices=True)
    return ia, ib


@dataclass
class TopicJoin:
    """One topic of both logs: buffered samples, the samples each side lacks, and the pairs
    handed to ``visit(field name, a values, b values, times)``."""

    topic: str
    wanted: set[str] | None  # signal field names to visit (None: all)
    visit: Callable[[str, str, np.ndarray, np.ndarray, np.ndarray], None]
    buffers: tuple[list, list] = field(default_factory=lambda: ([], []))
    lacks: tuple[Gap, Gap] = field(default_factory=lambda: (Gap(), Gap()))  # samples A lacks, B lacks
    fields: tuple[dict, dict] = field(default_factory=lambda: ({}, {}))  # per side: signal -> accessor
    window: tuple[int, int] | None = None  # compare only samples with log times in [start, end] ns

    def add(self, side: int, times: np.ndarray, columns: dict[str, np.ndarray], specs: dict[str, FieldSpec]) -> None:
        if self.window is not None:
            keep = (times >= self.window[0]) & (times <= self.window[1])
            if not keep.all():
                times, columns = times[keep], {n: c[keep] for n, c in columns.items()}
        if len(times):
            self.buffers[side].append((times, columns))
        if not self.fields[side]:
            self.fields[side].update(accessors(specs))

    def _take(self, side: int, horizon: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        pieces = self.buffers[side]
        if not pieces:
            return np.empty(0, np.int64), {}
        times = np.concatenate([p[0] for p in pieces]) if len(pieces) > 1 else pieces[0][0]
        names = set.intersection(*(set(p[1]) for p in pieces))
        cols = {n: payloads.concat([p[1][n] for p in pieces]) for n in names}
        cut = len(times) if horizon == np.inf else int(np.searchsorted(times, horizon, side="left"))
        rest = times[cut:]
        pieces.clear()
        if len(rest):
            pieces.append((rest, {n: c[cut:] for n, c in cols.items()}))
        return times[:cut], {n: c[:cut] for n, c in cols.items()}

    def flush(self, horizon: float) -> None:
        """Pair and visit every buffered sample below ``horizon`` (both sides have all of them)."""
        (ta, ca), (tb, cb) = self._take(0, horizon), self._take(1, horizon)
        if not len(ta) and not len(tb):
            return
        ia, ib = pair(ta, tb)
        self.lacks[1].add(np.delete(ta, ia))
        self.lacks[0].add(np.delete(tb, ib))
        if not len(ia):
            return
        fa, fb = self.fields
        for name in fa.keys() & fb.keys():
            if self.wanted is not None and name not in self.wanted:
                continue
            (na, ea), (nb, eb) = fa[name], fb[name]
            if na not in ca or nb not in cb:
                continue
            xa = ca[na][ia] if ea is None else ca[na][ia, ea]
            xb = cb[nb][ib] if eb is None else cb[nb][ib, eb]
            self.visit(self.topic, name, xa, xb, ta[ia])


def align(sides: tuple[Side, Side], joins: dict[str, TopicJoin]) -> None:
    """Advance both sides in log-time order, flushing every join below the common horizon."""
    iterators = [s.blocks(set(joins)) for s in sides]
    horizons, done = [-np.inf, -np.inf], [False, False]
    buffered: set[str] = set()  # the joins holding samples: only they are flushed (many topics, few per block)
    while not all(done):
        i = 0 if not done[0] and (done[1] or horizons[0] <= horizons[1]) else 1
        try:
            block, horizon = next(iterators[i])
        except StopIteration:
            done[i], horizons[i] = True, np.inf
        else:
            for topic, (times, columns) in block.items():
                joins[topic].add(i, times, columns, sides[i].specs(topic) or {})
                buffered.add(topic)
            horizons[i] = horizon
        for topic in list(buffered):
            join = joins[topic]
            join.flush(min(horizons))
            if not join.buffers[0] and not join.buffers[1]:
                buffered.discard(topic)
    for i, side in enumerate(sides):
        for topic, join in joins.items():
            if not join.fields[i]:
                join.fields[i].update(accessors(side.specs(topic) or {}))
