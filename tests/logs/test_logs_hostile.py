"""Hostile input to the log commands (issue 10: findings 2, 8, 10, 11, 12, 13): ``logs import``,
``logs info``, ``logs export``, ``logs recover`` and ``compare`` as a user meets them.

Every case asserts the exit code, exactly one line on stderr naming the file or option and no
traceback, and that nothing was left behind or damaged: every file under the case's folder is
byte for byte as before and no file was added (no partial log, no ``.part``, no CSV)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator.paths import ROOT
from tests.support.logs_make import MS, chunks, cut, damage, digest, official

TIME = "time,a.x,a.y\n"


def frictwin(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def text(tmp: Path, name: str, content: str | bytes) -> Path:
    path = tmp / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def npz(tmp: Path, name: str = "r.npz", **arrays) -> Path:
    path = tmp / name
    np.savez(path, **arrays)
    return path


def imp(source: Path, tmp: Path, fmt: str = "columns", *more) -> list:
    return ["logs", "import", source, "--format", fmt, *more, "-o", tmp / "out" / "log.mcap"]


def other_encoding(tmp: Path, encoding: str, schema_encoding: str) -> Path:
    return official(
        tmp / f"{encoding}.mcap",
        20,
        schema=b"\x0a\x03Foo",
        schema_encoding=schema_encoding,
        encoding=encoding,
        message=lambda i, t: bytes([i, 0, 1, 2]),
    )


def good(tmp: Path, name: str = "good.mcap", n: int = 100) -> Path:
    return official(tmp / name, n)


# (case id, builder: tmp -> command line, exit code, text the stderr line contains)
IMPORTS = [
    ("blank row after the header", lambda t: imp(text(t, "r.csv", TIME + "\n"), t), 2, "a header and at least one row"),
    ("blank rows only", lambda t: imp(text(t, "r.csv", TIME + " , , \n\n"), t), 2, "a header and at least one row"),
    ("empty file", lambda t: imp(text(t, "r.csv", ""), t), 2, "a header and at least one row"),
    ("negative time", lambda t: imp(text(t, "r.csv", TIME + "-0.5,1,2\n0,1,2\n"), t), 2, "row 1 is not a time"),
    ("NaN time", lambda t: imp(text(t, "r.csv", TIME + "0,1,2\nnan,1,2\n"), t), 2, "row 2 is not a time"),
    ("time beyond 9e9 s", lambda t: imp(text(t, "r.csv", TIME + "1e12,1,2\n"), t), 2, "row 1 is not a time"),
    (
        "time not increasing",
        lambda t: imp(text(t, "r.csv", TIME + "0,1,2\n0.2,1,2\n0.1,1,2\n"), t),
        2,
        "not increasing (row 3",
    ),
    ("only a time column", lambda t: imp(text(t, "r.csv", "time\n0\n1\n"), t), 2, "no signal columns besides"),
    ("non-UTF-8 CSV", lambda t: imp(text(t, "r.csv", b"time,a.\xe9\n0,1\n"), t), 2, "not a UTF-8 text file"),
    ("NUL byte in a CSV", lambda t: imp(text(t, "r.csv", b"time,a.x\n0,\x001\n"), t), 2, "r.csv"),
    (
        "duplicate columns",
        lambda t: imp(text(t, "r.csv", "time,a.x,a.y,a.x\n0,1,2,3\n"), t),
        2,
        "'a.x' appears twice (columns 2 and 4)",
    ),
    (
        "one signal under two spellings",
        lambda t: imp(text(t, "r.csv", "time,a.x,a::x\n0,1,2\n"), t),
        2,
        "are both the signal a.x",
    ),
    ("a short row", lambda t: imp(text(t, "r.csv", TIME + "0,1,2\n1,2\n"), t), 2, "row 3 has 2 values for 3 columns"),
    (
        "a cell that is no number",
        lambda t: imp(text(t, "r.csv", TIME + "0,1,oops\n"), t),
        2,
        "row 2, column 'a.y': not a number ('oops')",
    ),
    (
        "a column that is not instance.variable",
        lambda t: imp(text(t, "r.csv", "time,x\n0,1\n"), t),
        2,
        "r.csv: column 'x' is not instance.variable",
    ),
    (
        "a variable named t",
        lambda t: imp(text(t, "r.csv", "time,a.t\n0,1\n"), t),
        2,
        "r.csv: column 'a.t': 't' is the time",
    ),
    (
        "an empty column name",
        lambda t: imp(text(t, "r.csv", "time,,a.x\n0,1,2\n"), t),
        2,
        "r.csv: column '' is not instance.variable",
    ),
    (
        "a name without an instance",
        lambda t: imp(text(t, "r.csv", "time,.x\n0,1\n"), t),
        2,
        "r.csv: column '.x' is not instance.variable",
    ),
    ("the input is a folder", lambda t: imp(t, t), 2, "is a folder, not a regular file"),
    ("a missing input", lambda t: imp(t / "nope.csv", t), 2, "nope.csv: no such file"),
    (
        "a string npz column",
        lambda t: imp(npz(t, time=np.arange(3.0), **{"a.s": np.array(["x", "y", "z"])}), t),
        2,
        "column 'a.s' is not numeric",
    ),
    (
        "an object npz column",
        lambda t: imp(npz(t, time=np.arange(2.0), **{"a.o": np.array([{}, 1], dtype=object)}), t),
        2,
        "not a readable .npz file",
    ),
    (
        "a 0-d npz column",
        lambda t: imp(npz(t, time=np.arange(2.0), **{"a.x": np.array(1.0)}), t),
        2,
        "column 'a.x' is a single value",
    ),
    (
        "npz columns of other lengths",
        lambda t: imp(npz(t, time=np.arange(3.0), **{"a.x": np.arange(2.0)}), t),
        2,
        "column 'a.x' has 2 values for 3 time stamps",
    ),
    (
        "integers beyond 2**53",
        lambda t: imp(npz(t, time=np.arange(2.0), **{"a.n": np.array([1, 2**60])}), t),
        2,
        "beyond 2**53",
    ),
    ("a file that is no npz", lambda t: imp(text(t, "r.npz", b"PK\x03\x04garbage"), t), 2, "not a readable .npz"),
    (
        "a negative --step",
        lambda t: imp(text(t, "r.csv", TIME + "0,1,2\n"), t, "fmpy-ssp", "--step", "-1"),
        2,
        "--step: expected a positive step",
    ),
    ("a NaN --step", lambda t: imp(text(t, "r.csv", TIME + "0,1,2\n"), t, "fmpy-ssp", "--step", "nan"), 2, "--step"),
    (
        "ecos columns twice",
        lambda t: imp(text(t, "e.csv", "iterations,time,a::x[REAL],a.x\n0,0,1,2\n"), t, "ecos"),
        2,
        "two columns are the signal a.x",
    ),
    (
        "a libcosim file name",
        lambda t: imp(text(t, "plant.csv", "Time,StepCount,x\n0,0,1\n"), t, "libcosim"),
        2,
        "not a libcosim observer file",
    ),
]


def _existing_dir(t: Path) -> list:
    (t / "out.mcap").mkdir()
    return ["logs", "import", text(t, "r.csv", TIME + "0,1,2\n"), "--format", "columns", "-o", t / "out.mcap"]


def _recover_over(t: Path) -> list:
    full = good(t, "run.mcap", 3000)
    return ["logs", "recover", cut(full, full.stat().st_size // 2)]  # the default output run.mcap exists


LOGS = [
    ("import into an existing folder", _existing_dir, 2, "out.mcap: is a folder"),
    ("info on a text file", lambda t: ["logs", "info", text(t, "x.mcap", "hello")], 2, "not an MCAP file"),
    ("info on an empty file", lambda t: ["logs", "info", text(t, "x.mcap", "")], 2, "not an MCAP file"),
    ("info on a folder", lambda t: ["logs", "info", t], 2, "not a regular file"),
    (
        "info on garbage after the magic",
        lambda t: ["logs", "info", text(t, "x.mcap", b"\x89MCAP0\r\n" + bytes(64))],
        2,
        "not a readable MCAP log (unreadable record at byte 8",
    ),
    (
        "compare with a negative rtol",
        lambda t: ["compare", good(t), good(t), "--rtol", "-1"],
        2,
        "--rtol: expected a finite number >= 0, got -1.0",
    ),
    ("compare with a NaN atol", lambda t: ["compare", good(t), good(t), "--atol", "nan"], 2, "--atol"),
    ("compare with an infinite atol", lambda t: ["compare", good(t), good(t), "--atol", "inf"], 2, "--atol"),
    (
        "compare protobuf logs",
        lambda t: ["compare", other_encoding(t, "protobuf", "protobuf"), other_encoding(t, "protobuf", "protobuf")],
        2,
        "no signal frictwin can compare (not compared: /a (message encoding 'protobuf'",
    ),
    (
        "compare a CDR signal",
        lambda t: [
            "compare",
            other_encoding(t, "cdr", "ros2msg"),
            other_encoding(t, "cdr", "ros2msg"),
            "--signals",
            "a.x",
        ],
        2,
        "topic /a has message encoding 'cdr', which frictwin cannot read",
    ),
    (
        "compare an unknown topic",
        lambda t: ["compare", good(t), good(t), "--signals", "b.x"],
        2,
        "no topic for signal 'b.x'",
    ),
    (
        "compare an unknown field",
        lambda t: ["compare", good(t), good(t), "--signals", "a.z"],
        2,
        "topic /a has no field 'a.z'".replace("'a.z'", "'z'"),
    ),
    ("compare a missing log", lambda t: ["compare", good(t), t / "nope.mcap"], 2, "nope.mcap: no such log file"),
    ("export into a file", lambda t: ["logs", "export", good(t), "--csv", text(t, "file", "")], 2, "file"),
    (
        "export a text file",
        lambda t: ["logs", "export", text(t, "x.mcap", "no"), "--csv", t / "csv"],
        2,
        "not an MCAP file",
    ),
    ("recover over a finished log", _recover_over, 2, "run.mcap: already exists"),
    (
        "recover into a non-mcap name",
        lambda t: ["logs", "recover", good(t), "-o", t / "x.txt"],
        2,
        "the log must be an .mcap file",
    ),
    (
        "recover a text file",
        lambda t: ["logs", "recover", text(t, "x.mcap.part", "no"), "-o", t / "y.mcap"],
        2,
        "not an MCAP file",
    ),
    (
        "recover a file with no channel",
        lambda t: ["logs", "recover", text(t, "x.mcap.part", b"\x89MCAP0\r\n"), "-o", t / "y.mcap"],
        2,
        "nothing to recover",
    ),
]


def _half(t: Path) -> list:
    return ["compare", good(t, "a.mcap", 1000), good(t, "b.mcap", 400)]


def _lacking_signal(t: Path) -> list:
    fewer = official(
        t / "b.mcap",
        100,
        schema={"type": "object", "properties": {"x": {"type": "number"}}},
        message=lambda i, _: {"t": 0, "x": i / 8},
    )
    return ["compare", good(t, "a.mcap"), fewer]


def _crashed(t: Path) -> list:
    full = good(t, "a.mcap", 20_000)
    return ["compare", full, cut(full, full.stat().st_size * 2 // 3)]


def _corrupt(t: Path) -> list:
    full = official(t / "a.mcap", 20_000, chunk_size=32 << 10)
    return ["compare", full, damage(full, 1, "bad.mcap")[0]]


def _not_json(t: Path) -> list:
    bad = official(
        t / "b.mcap",
        100,
        message=lambda i, _: (
            b"\x00\xff not json" if i == 50 else json.dumps({"t": 0, "x": i / 8, "y": -float(i)}).encode()
        ),
    )
    return ["compare", good(t, "a.mcap"), bad]


def _dup_stamps(t: Path) -> list:
    a = official(t / "a.mcap", 100, stamp=lambda i: (i // 2) * MS)
    b = official(t / "b.mcap", 100, stamp=lambda i: (i // 2) * MS, message=lambda i, _: {"x": i / 8, "y": i * 1.0})
    return ["compare", a, b]


COMPARES = [  # exit 1: the table on stdout, one line on stderr
    ("a log covering less time", _half, 1, "signals differ or lack samples"),
    ("a log lacking a signal", _lacking_signal, 1, "1 of 2 signals differ"),
    ("a crashed .part", _crashed, 1, "with the logs (see FAILED)"),
    ("a corrupt chunk", _corrupt, 1, "with the logs (see FAILED)"),
    ("a payload that is not JSON", _not_json, 1, "with the logs (see FAILED)"),
    ("repeated time stamps that differ", _dup_stamps, 1, "1 of 2 signals differ"),
]


@pytest.mark.parametrize(
    "build,code,expected", [c[1:] for c in IMPORTS + LOGS + COMPARES], ids=[c[0] for c in IMPORTS + LOGS + COMPARES]
)
def test_hostile_input_is_one_line_and_leaves_nothing_behind(tmp_path, build, code, expected):
    argv = build(tmp_path)
    before = digest(tmp_path)
    folders = sorted(p for p in tmp_path.rglob("*") if p.is_dir())
    proc = frictwin(*argv)
    assert proc.returncode == code, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert expected in proc.stderr, proc.stderr
    assert digest(tmp_path) == before  # inputs unchanged, no partial output, no .part
    assert sorted(p for p in tmp_path.rglob("*") if p.is_dir()) == folders


def test_the_compare_failures_name_times_and_signals(tmp_path):
    folders = [tmp_path / n for n in "abc"]
    for folder in folders:
        folder.mkdir()
    assert "B LACKS 600 SAMPLES (t 0.4 .. 0.999 s)" in frictwin(*_half(folders[0])).stdout
    out = frictwin(*_lacking_signal(folders[1])).stdout
    assert [line for line in out.splitlines() if line.startswith("a.y")][0].endswith("ONLY IN A")
    out = frictwin(*_corrupt(folders[2])).stdout
    assert "FAILED: B" in out and "is unreadable" in out and "its messages are missing" in out and "LACKS" in out


@pytest.mark.parametrize("encoding,schema_encoding", [("protobuf", "protobuf"), ("cdr", "ros2msg")])
def test_info_lists_channels_it_cannot_read(tmp_path, encoding, schema_encoding):
    proc = frictwin("logs", "info", other_encoding(tmp_path, encoding, schema_encoding))
    assert proc.returncode == 0 and not proc.stderr
    assert (
        f"/a: 20 messages, 0 .. 0.019 s, message encoding {encoding} (schema s, {schema_encoding}): "
        f"not readable by frictwin" in proc.stdout
    )


def test_a_log_with_nan_and_repeated_stamps_compares_equal_to_itself(tmp_path):
    path = official(
        tmp_path / "a.mcap",
        60,
        stamp=lambda i: (i // 3) * MS,
        message=lambda i, _: b'{"t":0,"x":%s,"y":%d}' % (b"NaN" if i % 5 else b"1.5", i),
    )
    proc = frictwin("compare", path, path)
    assert proc.returncode == 0 and not proc.stderr and proc.stdout.count(" ok") == 2
    assert frictwin("logs", "info", path).returncode == 0


def test_export_of_a_damaged_log_writes_what_is_readable_and_says_what_is_not(tmp_path):
    full = official(tmp_path / "a.mcap", 20_000, chunk_size=32 << 10)
    bad, ci = damage(full, 1, "bad.mcap")
    proc = frictwin("logs", "export", bad, "--csv", tmp_path / "csv")
    assert proc.returncode == 1 and len(proc.stderr.splitlines()) == 1
    assert f"bytes {ci.chunk_start_offset}-" in proc.stderr and "Traceback" not in proc.stderr
    rows = (tmp_path / "csv" / "a.csv").read_text().splitlines()
    times = [float(r.split(",")[0]) for r in rows[1:]]
    lost = sum(1 for i in range(20_000) if ci.message_start_time <= i * MS <= ci.message_end_time)
    assert len(times) == 20_000 - lost and lost > 100
    assert not list((tmp_path / "csv").glob("*.part"))


def test_recover_with_the_default_output_and_the_part_left_alone(tmp_path):
    full = official(tmp_path / "src.mcap", 20_000, chunk_size=32 << 10)
    part = cut(full, chunks(full)[5].chunk_start_offset + 10, "run.mcap.part")
    before = part.read_bytes()
    proc = frictwin("logs", "recover", part)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "run.mcap").exists() and part.read_bytes() == before
    assert frictwin("compare", tmp_path / "run.mcap", tmp_path / "run.mcap").returncode == 0
    info = frictwin("logs", "info", tmp_path / "run.mcap").stdout
    assert "status    recovered" in info and "/a: " in info
