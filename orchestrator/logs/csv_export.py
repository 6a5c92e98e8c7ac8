"""A log as CSV files: what ``frictwin logs export`` writes."""

from __future__ import annotations

import csv
from pathlib import Path

from orchestrator.logs.reader import Log


def export_csv(log: Log, directory: Path) -> list[Path]:
    """One CSV per topic: time in seconds, then every field, full precision."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for topic in log.topics.values():
        target = directory / f"{topic.name.strip('/').replace('/', '_')}.csv"
        with open(target, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["t", *topic.fields])
            columns = [topic.t.tolist()] + [v.tolist() for v in topic.fields.values()]
            for row in zip(*columns, strict=True):
                writer.writerow([repr(x) for x in row])
        written.append(target)
    return written
