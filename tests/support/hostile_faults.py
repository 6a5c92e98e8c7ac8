"""Real ``frictwin`` processes under faults for tests/hostile: started, signalled, waited for, and
checked for what they leave: one line on stderr, the exit code, no process left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from orchestrator.paths import ROOT


def command(*args) -> list[str]:
    return [sys.executable, "-m", "orchestrator", *map(str, args)]


def frictwin(*args, timeout: float = 120, env: dict | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """A finished ``frictwin`` process (its output as text)."""
    return subprocess.run(command(*args), cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def start(*args, background: bool = False, env: dict | None = None) -> subprocess.Popen:
    """A ``frictwin`` process in its own session (a terminal's process group); ``background``:
    started as a shell without job control starts ``CMD &``, with SIGINT ignored."""
    sigint = signal.SIG_IGN if background else signal.SIG_DFL
    return subprocess.Popen(
        command(*args),
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, sigint),
    )


def wait_until(condition: Callable[[], bool], proc: subprocess.Popen | None = None, timeout: float = 120) -> None:
    """Until ``condition()``; fails if ``proc`` ends first or the time runs out."""
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended early ({proc.returncode}): {proc.communicate()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout} s")
        time.sleep(0.05)


def _parents() -> dict[int, int]:
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            out[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    return out


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children, theirs, ...)."""
    parents = _parents()
    found, frontier = [], [pid]
    while frontier:
        children = [p for p, parent in parents.items() if parent in frontier]
        found += children
        frontier = children
    return found


def alive(pid: int) -> bool:
    """Running (a zombie has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def assert_none_left(pids: list[int], timeout: float = 5.0) -> None:
    """Every one of ``pids`` has ended (within ``timeout``: a child may still be reaped)."""
    deadline = time.monotonic() + timeout
    while any(alive(p) for p in pids):
        if time.monotonic() > deadline:
            left = [p for p in pids if alive(p)]
            for p in left:
                os.kill(p, signal.SIGKILL)  # ours: the test started them
            raise AssertionError(f"processes left behind: {left}")
        time.sleep(0.05)


def ended(proc: subprocess.Popen, timeout: float = 60) -> tuple[int, str, str, float]:
    """(exit code, stdout, stderr, seconds it took) of a process told to end."""
    began = time.monotonic()
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kids = descendants(proc.pid)
        proc.kill()
        for p in kids:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        out, err = proc.communicate()
        raise AssertionError(f"did not end within {timeout} s: {err[-2000:]}") from None
    return proc.returncode, out, err, time.monotonic() - began


def one_line(err: str, starts: str = "frictwin: ") -> str:
    """The one line a refused input or a stopped command prints (no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err and lines[0].startswith(starts), err
    return lines[0]
