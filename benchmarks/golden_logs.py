"""Digests of every shipped scenario's samples, to show a refactor changed no value.

Each scenario of ``data/scenarios`` runs through ``frictwin run`` (a subprocess, as a user runs
it); the digest is a SHA-256 over every message of the log (topic, log time, payload bytes) in
file order, read with the mcap library alone, so wall times and paths in the metadata do not
count. Prints one line per scenario; ``--check FILE`` compares with a file of such lines.

    .venv/bin/python -m benchmarks.golden_logs [--stop-time 20] [--check before.txt]
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader

from orchestrator.paths import ROOT, SCENARIO_DIR


def digest(log: Path) -> str:
    """SHA-256 of every message's topic, log time and payload, in file order."""
    h = hashlib.sha256()
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            h.update(channel.topic.encode() + b"\0" + message.log_time.to_bytes(8, "little") + message.data)
    return h.hexdigest()


def run(scenario: Path, folder: Path, stop_time: float | None) -> str:
    log = folder / f"{scenario.stem}.mcap"
    extra = ["--stop-time", repr(stop_time)] if stop_time is not None else []
    done = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(scenario), "-o", str(log), *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    return f"{scenario.stem} exit {done.returncode} {digest(log) if log.exists() else '-'}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, help="shorten every run to this stop time [s]")
    parser.add_argument("--check", type=Path, help="a file of earlier lines to compare with")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        lines = [run(s, Path(tmp), args.stop_time) for s in sorted(SCENARIO_DIR.glob("*.toml"))]
    print("\n".join(lines))
    if args.check is not None:
        before = set(args.check.read_text().split("\n")) - {""}
        changed = sorted(set(lines) ^ before)
        print(
            f"{len(lines) - len(set(lines) - before)} of {len(lines)} as before"
            + (":\n" + "\n".join(changed) if changed else "")
        )
        return 1 if changed else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
