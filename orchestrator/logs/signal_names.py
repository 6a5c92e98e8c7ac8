"""Signal names: how ``compare`` and ``Log.signal`` address one value of a log.

A signal is ``TOPIC.FIELD``; the topic is the *longest prefix* of the name, up to a ``.``, that is
a topic (with or without its ``/``), and ``"TOPIC".FIELD`` names it explicitly. The field may
hold dots (``pose.x``) and, for an element of an array field, end in a 1-based index as FMI names
them (``x[2]``, ``m[1,3]``, row-major); a field whose own name is ``x[2]`` is found first.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

_INDEX = re.compile(r"^(.*)\[(\d+(?:,\d+)*)\]$")


def _topic_of(prefix: str, topics: set[str]) -> str | None:
    if prefix in topics:
        return prefix
    if not prefix.startswith("/") and f"/{prefix}" in topics:
        return f"/{prefix}"
    return None


def split(spec: str, topics: Iterable[str]) -> tuple[str, str] | None:
    """(topic, field) of a signal name, or None when no topic of the list starts it."""
    topics = topics if isinstance(topics, set | frozenset) else set(topics)
    if spec.startswith('"'):
        close = spec.find('"', 1)
        if close < 0 or spec[close + 1 : close + 2] != "." or len(spec) <= close + 2:
            return None
        topic = spec[1:close]
        return (topic, spec[close + 2 :]) if topic in topics else None
    dots = [i for i, c in enumerate(spec) if c == "."]
    for i in reversed(dots):
        topic = _topic_of(spec[:i], topics)
        if topic is not None and i + 1 < len(spec):
            return topic, spec[i + 1 :]
    return None


def name(topic: str, field: str, topics: Iterable[str]) -> str:
    """The shortest name that ``split`` reads back as (topic, field) against ``topics`` (a set
    is used as it is: a name per signal of many topics costs no copy of them)."""
    topics = topics if isinstance(topics, set | frozenset) and topic in topics else set(topics) | {topic}
    for candidate in (f"{topic.removeprefix('/')}.{field}", f"{topic}.{field}"):
        if split(candidate, topics) == (topic, field):
            return candidate
    return f'"{topic}".{field}'


def element(field: str) -> tuple[str, tuple[int, ...]] | None:
    """(array field, 1-based indices) of ``x[2]`` or ``m[1,3]``; None for a plain name."""
    match = _INDEX.match(field)
    if not match:
        return None
    return match.group(1), tuple(int(i) for i in match.group(2).split(","))


def flat_index(indices: tuple[int, ...], shape: tuple[int, ...]) -> int | None:
    """The 0-based row-major position of 1-based ``indices`` (one flat index, or one per
    dimension) in an array of ``shape``; None when out of range."""
    count = 1
    for d in shape:
        count *= d
    if len(indices) == 1:
        return indices[0] - 1 if 1 <= indices[0] <= count else None
    if len(indices) != len(shape) or any(not 1 <= i <= d for i, d in zip(indices, shape, strict=True)):
        return None
    flat = 0
    for i, d in zip(indices, shape, strict=True):
        flat = flat * d + (i - 1)
    return flat
