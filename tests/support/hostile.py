"""The conventions of the hostile suite (``tests/hostile/``, one module per area): a probe is an
attacker's or a careless user's input, and frictwin must answer it in one line.

A ``Case`` is a name, a function that builds the command line in a fresh folder (``tmp``), the
exit code and a piece of the one line on stderr. ``check`` runs it in this process
(``orchestrator.cli.main``: fast, with a timeout) or, with ``process=True``, as ``python -m
orchestrator``, and asserts: that exit code; exactly one line on stderr, starting ``frictwin:
error:`` and holding the piece; no traceback; every entry of ``tmp`` as it was (files byte for
byte, FIFOs and devices never opened), none added; and an empty temporary folder (each case
has its own, ``TMPDIR``). A module adds its cases to a list ``CASES`` and parametrizes one test
over it with ``ids=names(CASES)``; cases that take more than a second or so are marked slow.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import signal
import stat
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from orchestrator.paths import ROOT

TIMEOUT = 60.0  # seconds a case may take before it counts as hung
BIG = 64 << 20  # files larger than this are compared by size and time, not read


@dataclass(frozen=True)
class Case:
    name: str
    build: Callable[[Path], list]  # the command line's arguments, made in the case's folder
    code: int  # the exit code
    says: str  # a piece of the one line on stderr
    process: bool = False  # run as a process (a command that could hang or crash the test's)


def names(cases: list[Case]) -> list[str]:
    return [c.name for c in cases]


def frictwin(*args, env: dict | None = None, timeout: float = TIMEOUT, **kw) -> subprocess.CompletedProcess:
    """``python -m orchestrator ARGS`` from the repository root."""
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
        **kw,
    )


def _alarm(signum, frame):
    raise TimeoutError(f"the command took more than {TIMEOUT:g} s (hung)")


def in_process(*args, tmpdir: Path | None = None) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``orchestrator.cli.main(ARGS)`` in this process, with
    ``tmpdir`` as the temporary folder and a timeout."""
    from orchestrator.cli import main

    out, err = io.StringIO(), io.StringIO()
    saved = tempfile.tempdir
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, TIMEOUT)
    try:
        tempfile.tempdir = str(tmpdir) if tmpdir else saved
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        tempfile.tempdir = saved
    return code, out.getvalue(), err.getvalue()


def snapshot(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder``: (kind, sha256 of a regular file's bytes, or a device's numbers)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        st = path.lstat()
        if stat.S_ISREG(st.st_mode) and st.st_size > BIG:  # a sparse file of gigabytes: not read
            out[str(path.relative_to(folder))] = ("file", st.st_size, st.st_mtime_ns)
        elif stat.S_ISREG(st.st_mode):
            h = hashlib.sha256()
            with open(path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            out[str(path.relative_to(folder))] = ("file", st.st_size, h.hexdigest())
        else:
            out[str(path.relative_to(folder))] = (
                stat.S_IFMT(st.st_mode),
                st.st_rdev,
                os.readlink(path) if stat.S_ISLNK(st.st_mode) else "",
            )
    return out


def one_line(code: int, stderr: str, expected_code: int, says: str) -> None:
    """The answer to bad input: the exit code, one line, no traceback, the expected words."""
    assert code == expected_code, stderr
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("frictwin: error: "), stderr
    assert says in lines[0], f"{says!r} not in {lines[0]!r}"


def check(case: Case, tmp: Path, env: dict | None = None) -> tuple[int, str, str]:
    """Run ``case`` in the folder ``tmp`` and assert what the module docstring says."""
    work, scratch = tmp / "case", tmp / "tmp"
    work.mkdir(exist_ok=True)
    scratch.mkdir(exist_ok=True)
    argv = case.build(work)
    before = snapshot(work)
    if case.process:
        proc = frictwin(*argv, env={**(env or os.environ), "TMPDIR": str(scratch)})
        code, out, err = proc.returncode, proc.stdout, proc.stderr
    else:
        code, out, err = in_process(*argv, tmpdir=scratch)
    one_line(code, err, case.code, case.says)
    assert snapshot(work) == before, "the case's folder changed"
    assert not list(scratch.iterdir()), f"left in the temporary folder: {sorted(p.name for p in scratch.iterdir())}"
    return code, out, err
