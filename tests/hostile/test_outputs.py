"""Hostile output paths (issue 28): every command that writes a file or a folder refuses, before
anything is written, an output that is a device node, a FIFO, a folder (for a file) or a file
(for a folder), and an empty name (which used to write into the project's results/). Each is one
line and exit 2, and the node at the output path is left as it was (``tests/support/hostile.py``)."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest

from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.support.hostile import Case, check, in_process, names

T1 = SCENARIO_DIR / "t1-sine-ii.toml"


def fifo(tmp: Path, name: str) -> Path:
    os.mkfifo(tmp / name)
    return tmp / name


def device(tmp: Path, name: str) -> Path:
    """A character device node (/dev/null's numbers) at ``name``; a link to /dev/null without root."""
    path = tmp / name
    try:
        os.mknod(path, 0o666 | 0o020000, os.makedev(1, 3))
    except PermissionError:
        path.symlink_to("/dev/null")
    return path


def folder(tmp: Path, name: str) -> Path:
    (tmp / name).mkdir()
    return tmp / name


def file(tmp: Path, name: str) -> Path:
    (tmp / name).write_text("a file\n")
    return tmp / name


def link(tmp: Path) -> Path:
    (tmp / "x.mcap").symlink_to("/dev/null")
    return tmp / "x.mcap"


def log(tmp: Path) -> Path:
    """A finished log to read (compare, export): a copy of the module's."""
    path = tmp / "a.mcap"
    path.write_bytes(LOGS["a"].read_bytes())
    return path


def compare(tmp: Path, plot) -> list:
    return ["compare", log(tmp), log(tmp), "--plot", plot]


def csv(tmp: Path) -> Path:
    (tmp / "r.csv").write_text("time,a.x\n0,1\n1,2\n")
    return tmp / "r.csv"


LOGS: dict[str, Path] = {}
DEVICE = "is a character device, not a"
FIFO = "is a FIFO (named pipe), not a"

CASES = [
    # frictwin run -o
    Case("run -o a device", lambda t: ["run", T1, "-o", device(t, "x.mcap")], 2, f"x.mcap: {DEVICE} log file"),
    Case("run -o a FIFO", lambda t: ["run", T1, "-o", fifo(t, "x.mcap")], 2, f"x.mcap: {FIFO} log file"),
    Case("run -o ''", lambda t: ["run", T1, "-o", ""], 2, '-o "": an empty name; give the log file to write'),
    Case("run -o a folder", lambda t: ["run", T1, "-o", folder(t, "x.mcap")], 2, "x.mcap: is a folder, not a log file"),
    Case("run -o a link to /dev/null", lambda t: ["run", T1, "-o", link(t)], 2, f"x.mcap: {DEVICE} log file"),
    Case(
        "run -o beside a FIFO .part",
        lambda t: fifo(t, "x.mcap.part") and ["run", T1, "-o", t / "x.mcap"],
        2,
        f"x.mcap.part: {FIFO} log file",
    ),
    Case(
        "run -o below a file",
        lambda t: ["run", T1, "-o", file(t, "f") / "x.mcap"],
        2,
        "cannot make the log's folder",
    ),
    # compare --plot
    Case("compare --plot a FIFO", lambda t: compare(t, fifo(t, "p.png")), 2, f"p.png: {FIFO} plot"),
    Case("compare --plot ''", lambda t: compare(t, ""), 2, '--plot "": an empty name; give the plot to write'),
    Case("compare --plot a folder", lambda t: compare(t, folder(t, "p.png")), 2, "p.png: is a folder, not a plot"),
    Case("compare --plot a device", lambda t: compare(t, device(t, "p.png")), 2, f"p.png: {DEVICE} plot"),
    # logs export / recover / import
    Case("logs export --csv ''", lambda t: ["logs", "export", log(t), "--csv", ""], 2, '--csv "": an empty name'),
    Case(
        "logs export --csv a file",
        lambda t: ["logs", "export", log(t), "--csv", file(t, "csv")],
        2,
        "csv: is a regular file, not a folder",
    ),
    Case(
        "logs export --csv a FIFO",
        lambda t: ["logs", "export", log(t), "--csv", fifo(t, "csv")],
        2,
        "csv: is a FIFO (named pipe), not a folder",
    ),
    Case(
        "logs recover -o a FIFO",
        lambda t: ["logs", "recover", file(t, "x.mcap.part"), "-o", fifo(t, "y.mcap")],
        2,
        f"y.mcap: {FIFO} log file",
    ),
    Case(
        "logs recover -o ''",
        lambda t: ["logs", "recover", file(t, "x.mcap.part"), "-o", ""],
        2,
        '-o "": an empty name',
    ),
    Case(
        "logs import -o a device",
        lambda t: ["logs", "import", csv(t), "--format", "columns", "-o", device(t, "y.mcap")],
        2,
        f"y.mcap: {DEVICE} log file",
    ),
    Case(
        "logs import -o a FIFO",
        lambda t: ["logs", "import", csv(t), "--format", "columns", "-o", fifo(t, "y.mcap")],
        2,
        f"y.mcap: {FIFO} log file",
    ),
    Case(
        "logs import -o ''",
        lambda t: ["logs", "import", csv(t), "--format", "columns", "-o", ""],
        2,
        '-o "": an empty name',
    ),
    # the exports
    Case("export-ssp -o a FIFO", lambda t: ["export-ssp", T1, "-o", fifo(t, "x.ssp")], 2, f"x.ssp: {FIFO} .ssp file"),
    Case("export-ssp -o a device", lambda t: ["export-ssp", T1, "-o", device(t, "x.ssp")], 2, f"x.ssp: {DEVICE}"),
    Case("export-ssp -o ''", lambda t: ["export-ssp", T1, "-o", ""], 2, '-o "": an empty name; give the .ssp file'),
    Case("export-ssp -o a folder", lambda t: ["export-ssp", T1, "-o", folder(t, "x.ssp")], 2, "x.ssp: is a folder"),
    Case("export-fmu -o a FIFO", lambda t: ["export-fmu", T1, "-o", fifo(t, "x.fmu")], 2, f"x.fmu: {FIFO} .fmu file"),
    Case("export-fmu -o a device", lambda t: ["export-fmu", T1, "-o", device(t, "x.fmu")], 2, f"x.fmu: {DEVICE}"),
    Case("export-fmu -o ''", lambda t: ["export-fmu", T1, "-o", ""], 2, '-o "": an empty name; give the .fmu file'),
    # output folders
    Case("study -o ''", lambda t: ["study", "t1-sine", "-o", ""], 2, '-o "": an empty name; give the folder'),
    Case(
        "study -o a file", lambda t: ["study", "t1-sine", "-o", file(t, "d")], 2, "d: is a regular file, not a folder"
    ),
    Case("study -o a FIFO", lambda t: ["study", "t1-sine", "-o", fifo(t, "d")], 2, "d: is a FIFO (named pipe), not a"),
    Case("sweep -o ''", lambda t: ["sweep", "t2-gains", "-o", ""], 2, '-o "": an empty name; give the folder'),
    Case("sweep -o a device", lambda t: ["sweep", "t2-gains", "-o", device(t, "d")], 2, "d: is a character device"),
    Case("calibrate -o ''", lambda t: ["calibrate", "stribeck-rig", "-o", ""], 2, '-o "": an empty name'),
    Case(
        "calibrate -o a FIFO",
        lambda t: ["calibrate", "stribeck-rig", "-o", fifo(t, "d")],
        2,
        "d: is a FIFO (named pipe), not a folder",
    ),
    # as a process: a FIFO never blocks the command
    Case("run -o a FIFO (process)", lambda t: ["run", T1, "-o", fifo(t, "x.mcap")], 2, FIFO, process=True),
]


def block(tmp: Path, name: str) -> Path:
    """A block device node at ``name`` (a loop device's numbers); a link to one without root."""
    path = tmp / name
    try:
        os.mknod(path, 0o600 | stat.S_IFBLK, os.makedev(7, 0))
    except PermissionError:
        found = next((d for d in Path("/dev").iterdir() if d.is_block_device()), None)
        if found is None:
            pytest.skip("no block device to link to, and mknod needs root")
        path.symlink_to(found)
    return path


def sock(tmp: Path, name: str) -> Path:
    """A listening Unix socket at ``name`` (kept open for the case)."""
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(tmp / name))
    SOCKETS.append(server)
    return tmp / name


def to_fifo(tmp: Path, name: str) -> Path:
    """A symbolic link at ``name`` to a FIFO beside it."""
    (tmp / name).symlink_to(fifo(tmp, "pipe"))
    return tmp / name


SOCKETS: list[socket.socket] = []
LONG = "x" * 300  # longer than a file name may be (255 bytes)
BLOCK = "is a block device, not a"
SOCKET = "is a socket, not a"

CASES += [
    Case("run -o a socket", lambda t: ["run", T1, "-o", sock(t, "x.mcap")], 2, f"x.mcap: {SOCKET} log file"),
    Case("run -o a block device", lambda t: ["run", T1, "-o", block(t, "x.mcap")], 2, f"x.mcap: {BLOCK} log file"),
    Case("run -o a link to a FIFO", lambda t: ["run", T1, "-o", to_fifo(t, "x.mcap")], 2, f"x.mcap: {FIFO} log file"),
    Case("run -o .", lambda t: ["run", T1, "-o", "."], 2, "-o .: is a folder, not a log file"),
    Case("run -o a folder's name", lambda t: ["run", T1, "-o", f"{t}/new/"], 2, "the log must be an .mcap file"),
    Case(
        "run -o a name of 300 characters",
        lambda t: ["run", T1, "-o", t / f"{LONG}.mcap"],
        2,
        "cannot check the output (File name too long)",
    ),
    Case("compare --plot a socket", lambda t: compare(t, sock(t, "p.png")), 2, f"p.png: {SOCKET} plot"),
    Case(
        "logs export --csv a block device",
        lambda t: ["logs", "export", log(t), "--csv", block(t, "csv")],
        2,
        f"csv: {BLOCK} folder",
    ),
    Case(
        "logs recover -o a folder",
        lambda t: ["logs", "recover", file(t, "x.mcap.part"), "-o", folder(t, "y.mcap")],
        2,
        "y.mcap: is a folder, not a log file",
    ),
    Case(
        "logs import -o a folder",
        lambda t: ["logs", "import", csv(t), "--format", "columns", "-o", folder(t, "y.mcap")],
        2,
        "y.mcap: is a folder, not a log file",
    ),
    Case("export-ssp -o a socket", lambda t: ["export-ssp", T1, "-o", sock(t, "x.ssp")], 2, f"x.ssp: {SOCKET} .ssp"),
    Case(
        "export-ssp -o a name of 300 characters",
        lambda t: ["export-ssp", T1, "-o", t / f"{LONG}.ssp"],
        2,
        "cannot check the output (File name too long)",
    ),
    Case("export-fmu -o a folder", lambda t: ["export-fmu", T1, "-o", folder(t, "x.fmu")], 2, "x.fmu: is a folder"),
    Case("export-fmu -o a socket", lambda t: ["export-fmu", T1, "-o", sock(t, "x.fmu")], 2, f"x.fmu: {SOCKET} .fmu"),
    Case("study -o a block device", lambda t: ["study", "t1-sine", "-o", block(t, "d")], 2, f"d: {BLOCK} folder"),
    Case("sweep -o a FIFO", lambda t: ["sweep", "t2-gains", "-o", fifo(t, "d")], 2, f"d: {FIFO} folder"),
    Case(
        "sweep -o a file", lambda t: ["sweep", "t2-gains", "-o", file(t, "d")], 2, "d: is a regular file, not a folder"
    ),
    Case("calibrate -o a file", lambda t: ["calibrate", "stribeck-rig", "-o", file(t, "d")], 2, "d: is a regular file"),
    Case(
        "calibrate -o a socket", lambda t: ["calibrate", "stribeck-rig", "-o", sock(t, "d")], 2, f"d: {SOCKET} folder"
    ),
]


@pytest.fixture(autouse=True)
def _close_sockets():
    yield
    while SOCKETS:
        SOCKETS.pop().close()


@pytest.fixture(scope="module", autouse=True)
def a_log(tmp_path_factory):
    """One short finished log for the commands that read one."""
    path = tmp_path_factory.mktemp("log") / "a.mcap"
    code, _, err = in_process("run", T1, "--stop-time", "0.05", "-o", path)
    assert code == 0, err
    LOGS["a"] = path


@pytest.mark.parametrize("case", CASES, ids=names(CASES))
def test_hostile_output(tmp_path, case):
    check(case, tmp_path)


def test_an_empty_output_writes_nothing_into_results(tmp_path):
    """``-o ""`` used to write results/t1-sine-ii.mcap: now nothing is written there."""
    results = ROOT / "results"
    before = sorted(results.rglob("*")) if results.exists() else []
    code, _, err = in_process("run", T1, "--stop-time", "0.05", "-o", "")
    assert code == 2 and '-o "": an empty name' in err, err
    assert (sorted(results.rglob("*")) if results.exists() else []) == before


def test_a_device_at_the_output_is_left_a_device(tmp_path):
    """The node at ``-o`` is the same node afterwards (not a log renamed over it)."""
    node = device(tmp_path, "x.mcap")
    st = os.lstat(node)
    code, _, err = in_process("run", T1, "--stop-time", "0.05", "-o", node)
    assert code == 2, err
    after = os.lstat(node)
    assert (after.st_mode, after.st_rdev, after.st_ino) == (st.st_mode, st.st_rdev, st.st_ino)
    assert not (tmp_path / "x.mcap.part").exists()
