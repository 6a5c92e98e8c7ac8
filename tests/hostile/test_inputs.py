"""Hostile inputs of any size (issue 28): input tables, calibration data and imported results
from devices, FIFOs, folders, sparse files beyond the size limit, times the time base cannot
hold, steps that do not fit. Each is one line and exit 2, nothing left behind
(``tests/support/hostile.py``); and Ecos' string columns, which an import leaves out."""

from __future__ import annotations

import math
import os
import socket
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.calibration.data import MAX_GRID
from orchestrator.cosim.tables.table import MAX_TABLE
from orchestrator.logs.importers import MAX_RESULTS
from orchestrator.logs.reader import read_log
from orchestrator.paths import SCENARIO_DIR
from tests.support.hostile import Case, check, in_process, names

TABLE_SCENARIO = 'stop_time = 1.0\nstep = 0.125\n[instances.tab]\ntable = "{table}"\n{more}'
CALIBRATION = """name = "h"
data = "{data}"
model = "Pendulum"
inputs = {{ u = "u" }}
outputs = {{ x1 = "y" }}
window = [0.0, 1.0]
step = {step}
[parameters]
theta1 = {{ start = 5.0, bounds = [0.1, 50.0] }}
"""


def fifo(tmp: Path, name: str) -> Path:
    os.mkfifo(tmp / name)
    return tmp / name


def sparse(tmp: Path, name: str, size: int) -> Path:
    """A file of ``size`` bytes that takes no room (a hole)."""
    path = tmp / name
    with open(path, "wb") as f:
        f.truncate(size)
    return path


def link(tmp: Path, name: str, target: str) -> Path:
    (tmp / name).symlink_to(target)
    return tmp / name


def text(tmp: Path, name: str, content: str | bytes) -> Path:
    path = tmp / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def table_run(tmp: Path, table, more: str = "") -> list:
    scenario = text(tmp, "s.toml", TABLE_SCENARIO.format(table=table, more=more))
    return ["run", scenario, "-o", tmp / "out.mcap"]


def times(*cells: str) -> str:
    """A table whose second row's time is each of ``cells`` in turn (rows 0, cell, 2)."""
    return "".join(f"time,u\n0,1\n{c},2\n2,3\n" for c in cells)


def calibrate(tmp: Path, data, step: str = "0.001") -> list:
    path = text(tmp, "cal.toml", CALIBRATION.format(data=data, step=step))
    return ["calibrate", path, "-o", tmp / "out"]


def measured(tmp: Path, rows: list[str] | None = None) -> str:
    body = rows or [f"{k / 1000},{math.sin(k / 100)},0.0" for k in range(1001)]
    text(tmp, "d.csv", "time,u,y\n" + "\n".join(body) + "\n")
    return "d.csv"


def imported(tmp: Path, source, fmt: str = "columns") -> list:
    return ["logs", "import", source, "--format", fmt, "-o", tmp / "out.mcap"]


def npz_bomb(tmp: Path) -> Path:
    """An .npz whose zip directory says its array unpacks to 3 GiB (only the directory is read)."""
    path = tmp / "r.npz"
    np.savez(path, time=np.arange(3.0), **{"a.x": np.arange(3.0)})
    data = bytearray(path.read_bytes())
    at = data.find(b"PK\x01\x02")
    data[at + 24 : at + 28] = (3 << 30).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    return path


GIB = f"{MAX_TABLE / 2**30:.1f} GiB"
BEYOND = "s is beyond the 9,007,199 s (2^53 ns, about 104 days) frictwin's time base holds"

CASES = [
    # input tables
    Case("table /dev/zero", lambda t: table_run(t, "/dev/zero"), 2, "/dev/zero: is a character device, not a regular"),
    Case("table /dev/urandom", lambda t: table_run(t, "/dev/urandom"), 2, "/dev/urandom: is a character device"),
    Case("table a FIFO", lambda t: table_run(t, fifo(t, "u.csv")), 2, "u.csv: is a FIFO (named pipe), not a regular"),
    Case("table a folder", lambda t: table_run(t, t), 2, "is a folder, not a regular file"),
    Case("table a link to /dev/zero", lambda t: table_run(t, link(t, "u.csv", "/dev/zero")), 2, "is a character"),
    Case(
        "table 2 GiB sparse",
        lambda t: table_run(t, sparse(t, "u.csv", 2 << 30)),
        2,
        f"u.csv: 2.0 GiB, more than the {GIB} frictwin reads as an input table",
    ),
    Case(
        "table log beyond the limit",
        lambda t: table_run(t, sparse(t, "u.mcap", MAX_TABLE + 1), 'topic = "/x"\n'),
        2,
        f"more than the {GIB} frictwin reads",
    ),
    Case("table time 1e30", lambda t: table_run(t, text(t, "u.csv", times("1e30"))), 2, f"'1e30' {BEYOND}"),
    Case("table time 1e400", lambda t: table_run(t, text(t, "u.csv", times("1e400"))), 2, f"'1e400' {BEYOND}"),
    Case("table time -1e30", lambda t: table_run(t, text(t, "u.csv", times("-1e30"))), 2, f"'-1e30' {BEYOND}"),
    Case(
        "table time 1e999999999",
        lambda t: table_run(t, text(t, "u.csv", times("1e999999999"))),
        2,
        f"'1e999999999' {BEYOND}",
    ),
    Case(
        "table time of 30 digits",
        lambda t: table_run(t, text(t, "u.csv", times("9" * 30))),
        2,
        f"'{'9' * 30}' {BEYOND}",
    ),
    Case(
        "table time of 100,000 digits",
        lambda t: table_run(t, text(t, "u.csv", times("9" * 100_000))),
        2,
        "(100,000 characters) s is beyond the 9,007,199 s",
    ),
    Case(
        "table of random bytes",
        lambda t: table_run(t, text(t, "u.csv", np.random.default_rng(1).bytes(4096))),
        2,
        "not a UTF-8 text file",
    ),
    Case(
        "table in UTF-16",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1\n".encode("utf-16"))),
        2,
        "not a UTF-8 text file",
    ),
    Case(
        "table cell of 200 kB",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0," + "1" * 200_000 + "\n")),
        2,
        "not a CSV file (field larger than field limit",
    ),
    # calibration data
    Case("data /dev/zero", lambda t: calibrate(t, "/dev/zero"), 2, "data: /dev/zero: is a character device"),
    Case("data /dev/urandom", lambda t: calibrate(t, "/dev/urandom"), 2, "data: /dev/urandom: is a character device"),
    Case("data a FIFO", lambda t: calibrate(t, fifo(t, "d.csv")), 2, "d.csv: is a FIFO (named pipe)"),
    Case("data a folder", lambda t: calibrate(t, t), 2, "is a folder, not a regular file"),
    Case(
        "data 2 GiB sparse",
        lambda t: calibrate(t, sparse(t, "d.csv", 2 << 30)),
        2,
        "d.csv: 2.0 GiB, more than the 1.0 GiB frictwin reads as calibration data",
    ),
    Case(
        "data time 1e30",
        lambda t: calibrate(t, measured(t, ["0,0,0", "1e30,0,0"])),
        2,
        "line 3: time '1e30' is beyond the 9,007,199 s",
    ),
    Case(
        "data time 1e400",
        lambda t: calibrate(t, measured(t, ["0,0,0", "1e400,0,0"])),
        2,
        "line 3: time '1e400' is not a finite number",
    ),
    Case("step 1e-12", lambda t: calibrate(t, measured(t), "1e-12"), 2, "step: 1e-12 s is less than the time base's"),
    Case(
        "step 1e-9",
        lambda t: calibrate(t, measured(t), "1e-9"),
        2,
        f"step: 1e-09 s over the window [0, 1] s makes 1,000,000,001 grid points, more than the {MAX_GRID:,}",
    ),
    # imported results
    Case("import /dev/zero", lambda t: imported(t, "/dev/zero"), 2, "/dev/zero: is a character device"),
    Case("import a FIFO", lambda t: imported(t, fifo(t, "r.csv")), 2, "r.csv: is a FIFO (named pipe)"),
    Case(
        "import 2 GiB sparse",
        lambda t: imported(t, sparse(t, "r.csv", 2 << 30)),
        2,
        "r.csv: 2.0 GiB, more than the 1.0 GiB frictwin reads as a result file",
    ),
    Case("import an ecos FIFO", lambda t: imported(t, fifo(t, "e.csv"), "ecos"), 2, "e.csv: is a FIFO"),
    Case("import an .npz FIFO", lambda t: imported(t, fifo(t, "r.npz")), 2, "r.npz: is a FIFO"),
    Case("import an .npz bomb", lambda t: imported(t, npz_bomb(t)), 2, "its arrays unpack to 3.0 GiB, more than"),
    Case(
        "import time 1e30",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n0,1\n1e30,2\n")),
        2,
        "time 1e+30 in row 2 is not a time a log can hold",
    ),
    Case(
        "import an Ecos string with the separator",
        lambda t: imported(t, text(t, "e.csv", "iterations, time, a::x[REAL], a::s[STR]\n0, 0, 1.0, x, y\n"), "ecos"),
        2,
        "row 2 has 5 values for 4 columns (a string column's value holds the separator",
    ),
    # a FIFO as a process: nothing may block the command
    Case("table a FIFO (process)", lambda t: table_run(t, fifo(t, "u.csv")), 2, "is a FIFO", process=True),
]


def sock(tmp: Path, name: str) -> Path:
    """A listening Unix socket at ``name`` (kept open for the case)."""
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(tmp / name))
    SOCKETS.append(server)
    return tmp / name


def wide(tmp: Path, n: int) -> Path:
    """A table of ``n`` columns (two rows) whose last column's name repeats the first's."""
    names = [f"c{i}" for i in range(n - 1)] + ["c0"]
    return text(
        tmp, "u.csv", "time," + ",".join(names) + "\n" + "".join(f"{t}," + ",".join("1" * n) + "\n" for t in (0, 2))
    )


def npz_objects(tmp: Path) -> Path:
    """An .npz whose column is an object array (loading it would unpickle)."""
    path = tmp / "r.npz"
    np.savez(path, time=np.arange(3.0), **{"a.x": np.array([{}, 1, 2], dtype=object)})
    return path


SOCKETS: list[socket.socket] = []
TAB = "/case/u.csv"  # the scenario names the table by its whole path

CASES += [
    # input tables: their content
    Case("table time nan", lambda t: table_run(t, text(t, "u.csv", times("nan"))), 2, f"{TAB}: line 3: time column"),
    Case("table time inf", lambda t: table_run(t, text(t, "u.csv", times("inf"))), 2, "'inf' is not a number"),
    Case(
        "table times decreasing",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1\n2,2\n1,3\n")),
        2,
        f"{TAB}: line 4: time 1.0 s is before the previous time 2.0 s",
    ),
    Case(
        "table times 1 ps apart",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1\n1e-12,2\n2,3\n")),
        2,
        "line 3: time 1e-12 is less than 1 ns after 0 (the master's time base is 1 ns)",
    ),
    Case("table empty", lambda t: table_run(t, text(t, "u.csv", "")), 2, f"{TAB}: empty (expected a header line"),
    Case("table header only", lambda t: table_run(t, text(t, "u.csv", "time,u\n")), 2, f"{TAB}: no data rows"),
    Case(
        "table a short row",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1\n1\n")),
        2,
        "line 3: 1 cells, the header has 2",
    ),
    Case(
        "table a long row",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1\n1,2,3\n")),
        2,
        "line 3: 3 cells, the header has 2",
    ),
    Case(
        "table a nameless column",
        lambda t: table_run(t, text(t, "u.csv", "time,\n0,1\n")),
        2,
        "line 1: column 2 has no name",
    ),
    Case(
        "table a column twice",
        lambda t: table_run(t, text(t, "u.csv", "time,u,u\n0,1,1\n")),
        2,
        "column 'u' appears twice",
    ),
    Case("table 100,000 columns, one twice", lambda t: table_run(t, wide(t, 100_000)), 2, "column 'c0' appears twice"),
    Case(
        "table value nan",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,nan\n2,3\n")),
        2,
        "line 2: 'nan' is not a number",
    ),
    Case(
        "table value 1e400",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1e400\n2,3\n")),
        2,
        "'1e400' is not a finite Float64",
    ),
    Case(
        "table too short for the run",
        lambda t: table_run(t, text(t, "u.csv", "time,u\n0,1\n0.5,2\n")),
        2,
        "the table ends at 0.5 s",
    ),
    Case("table missing", lambda t: table_run(t, t / "none.csv"), 2, "none.csv: no such file"),
    Case("table a socket", lambda t: table_run(t, sock(t, "u.csv")), 2, f"{TAB}: is a socket, not a regular file"),
    Case(
        "table an MCAP of junk",
        lambda t: table_run(t, text(t, "u.mcap", bytes(range(256)) * 8), 'topic = "/x"\n'),
        2,
        "u.mcap: not an MCAP file",
    ),
    # calibration data: its content and the step
    Case(
        "data nan inside the window",
        lambda t: calibrate(t, measured(t, ["0,0,0", "0.5,0,nan", "1,0,0"])),
        2,
        "column 'y': line 3: NaN at t = 0.5 s",
    ),
    Case(
        "data without the output column",
        lambda t: calibrate(t, text(t, "d.csv", "time,u\n0,0\n1,0\n").name),
        2,
        "d.csv has no column 'y'",
    ),
    Case("data empty", lambda t: calibrate(t, text(t, "d.csv", "").name), 2, "/case/d.csv: expected a header"),
    Case(
        "data shorter than the window",
        lambda t: calibrate(t, measured(t, ["0,0,0", "0.5,0,0"])),
        2,
        "window: [0, 1] s is outside the data",
    ),
    Case(
        "data times decreasing",
        lambda t: calibrate(t, measured(t, ["0,0,0", "1,0,0", "0.5,0,0"])),
        2,
        "line 4: time 0.5 s does not come after",
    ),
    Case(
        "data random bytes",
        lambda t: calibrate(t, text(t, "d.csv", bytes(range(128, 256)) * 32).name),
        2,
        "/case/d.csv: not a CSV file",
    ),
    Case("data missing", lambda t: calibrate(t, "none.csv"), 2, "/case/none.csv: no such file"),
    Case(
        "data a link to /dev/zero",
        lambda t: calibrate(t, link(t, "d.csv", "/dev/zero")),
        2,
        "/dev/zero: is a character device",
    ),
    Case("data a socket", lambda t: calibrate(t, sock(t, "d.csv")), 2, "d.csv: is a socket, not a regular file"),
    Case("step -1", lambda t: calibrate(t, measured(t), "-1"), 2, "step: expected a positive time in seconds, got -1"),
    Case(
        "step nan", lambda t: calibrate(t, measured(t), "nan"), 2, "step: expected a positive time in seconds, got nan"
    ),
    Case(
        "step inf", lambda t: calibrate(t, measured(t), "inf"), 2, "step: expected a positive time in seconds, got inf"
    ),
    Case(
        "step 1e30",
        lambda t: calibrate(t, measured(t), "1e30"),
        2,
        "window: [0, 1] s is shorter than one step (1e+30 s)",
    ),
    Case(
        "step a string",
        lambda t: calibrate(t, measured(t), '"x"'),
        2,
        "step: expected a positive time in seconds, got 'x'",
    ),
    # imported results: their content
    Case(
        "import random bytes",
        lambda t: imported(t, text(t, "r.csv", bytes(range(128, 256)) * 32)),
        2,
        "r.csv: not a UTF-8 text file",
    ),
    Case(
        "import empty", lambda t: imported(t, text(t, "r.csv", "")), 2, "r.csv: expected a header and at least one row"
    ),
    Case(
        "import header only",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n")),
        2,
        "expected a header and at least one row",
    ),
    Case(
        "import time nan",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n0,1\nnan,2\n")),
        2,
        "time nan in row 2 is not a time a log can hold",
    ),
    Case(
        "import time -1",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n-1,1\n2,2\n")),
        2,
        "time -1.0 in row 1 is not a time",
    ),
    Case(
        "import times decreasing",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n0,1\n2,2\n1,3\n")),
        2,
        "the time column is not increasing (row 3",
    ),
    Case(
        "import time of 100,000 digits",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n0,1\n" + "9" * 100_000 + ",2\n")),
        2,
        "in row 2 is not a time a log can hold",
    ),
    Case(
        "import no time column",
        lambda t: imported(t, text(t, "r.csv", "a.x,b.y\n0,1\n")),
        2,
        "r.csv: no 'time' column (columns: a.x, b.y)",
    ),
    Case(
        "import a column not instance.variable",
        lambda t: imported(t, text(t, "r.csv", "time,x\n0,1\n")),
        2,
        "column 'x' is not instance.variable",
    ),
    Case(
        "import a cell of 200 kB",
        lambda t: imported(t, text(t, "r.csv", "time,a.x\n0," + "1" * 200_000 + "\n")),
        2,
        "field larger than field limit",
    ),
    Case("import a folder", lambda t: imported(t, t), 2, "is a folder, not a regular file"),
    Case("import /dev/urandom", lambda t: imported(t, "/dev/urandom"), 2, "/dev/urandom: is a character device"),
    Case("import a socket", lambda t: imported(t, sock(t, "r.csv")), 2, "r.csv: is a socket, not a regular file"),
    Case(
        "import an .npz of junk",
        lambda t: imported(t, text(t, "r.npz", bytes(range(256)) * 16)),
        2,
        "r.npz: not a readable .npz file",
    ),
    Case(
        "import an .npz that would unpickle",
        lambda t: imported(t, npz_objects(t)),
        2,
        "Object arrays cannot be loaded when allow_pickle=False",
    ),
    Case("import ecos /dev/zero", lambda t: imported(t, "/dev/zero", "ecos"), 2, "/dev/zero: is a character device"),
    Case(
        "import ecos random bytes",
        lambda t: imported(t, text(t, "e.csv", bytes(range(128, 256)) * 32), "ecos"),
        2,
        "e.csv: not a UTF-8 text file",
    ),
    Case(
        "import ecos 2 GiB sparse",
        lambda t: imported(t, sparse(t, "e.csv", 2 << 30), "ecos"),
        2,
        "e.csv: 2.0 GiB, more than the 1.0 GiB",
    ),
    Case(
        "import ecos without time",
        lambda t: imported(t, text(t, "e.csv", "iterations, a::x[REAL]\n0, 1\n"), "ecos"),
        2,
        "expected the columns iterations, time, ...",
    ),
    Case(
        "import ecos time 1e30",
        lambda t: imported(t, text(t, "e.csv", "iterations, time, a::x[REAL]\n0, 0, 1\n1, 1e30, 2\n"), "ecos"),
        2,
        "time 1e+30 in row 2 is not a time a log can hold",
    ),
]


T1 = SCENARIO_DIR / "t1-sine-ii.toml"
CASES += [
    # a paced run's factor: finite, and the run's wall time within the time base
    Case(
        "--realtime inf",
        lambda t: ["run", T1, "--realtime", "inf", "-o", t / "x.mcap"],
        2,
        "--realtime inf: the factor must be > 0 and finite",
    ),
    Case(
        "--realtime=-inf",
        lambda t: ["run", T1, "--realtime=-inf", "-o", t / "x.mcap"],
        2,
        "--realtime -inf: the factor must be > 0",
    ),
    Case(
        "--realtime 1e-300",
        lambda t: ["run", T1, "--realtime", "1e-300", "--stop-time", "0.01", "-o", t / "x.mcap"],
        2,
        "--realtime 1e-300: the run's 0.01 s would take 1e+298 s of wall time, beyond the 9,007,199 s",
    ),
    Case(
        "--realtime 1e-6 over 40 s",
        lambda t: ["run", T1, "--realtime", "1e-6", "-o", t / "x.mcap"],
        2,
        "the run's 40 s would take 4e+07 s of wall time, beyond",
    ),
]


@pytest.fixture(autouse=True)
def _close_sockets():
    yield
    while SOCKETS:
        SOCKETS.pop().close()


@pytest.mark.parametrize("case", CASES, ids=names(CASES))
def test_hostile_input(tmp_path, case):
    check(case, tmp_path)


def test_the_limits_are_large_enough_for_real_use():
    """A table or an imported result of a 1 kHz hour of four signals fits (about 230 MB)."""
    assert MAX_TABLE >= 512 << 20 and MAX_RESULTS >= 512 << 20 and MAX_GRID >= 3_600_000


def test_an_ecos_csv_with_string_columns_is_imported_without_them(tmp_path):
    """Ecos writes a column ``[STR]`` for every String variable (the Reference FMU Feedthrough's
    header below): the import keeps the numbers and says which strings it left out."""
    csv = tmp_path / "ecos.csv"
    csv.write_text(
        "iterations, time, ft::Float64_continuous_output[REAL], ft::Int32_output[INT], ft::Boolean_output[BOOL], "
        "ft::String_output[STR], ft::String_input[STR]\n"
        "0, 0, 0.000000, 0, 0, Set me!, Set me!\n"
        "1, 0.1, 0.250000, 3, 1, Set me!, Set me!\n"
    )
    code, out, err = in_process("logs", "import", csv, "--format", "ecos", "-o", tmp_path / "e.mcap")
    assert code == 0, err
    assert err.strip() == (
        f"frictwin: note: {csv}: left out the string columns ft.String_output, ft.String_input: a log holds numbers"
    )
    log = read_log(tmp_path / "e.mcap")
    t, y = log.signal("ft.Float64_continuous_output")
    assert t.tolist() == [0, 100_000_000] and y.tolist() == [0.0, 0.25]
    assert log.signal("ft.Int32_output")[1].tolist() == [0.0, 3.0]
    assert "String_output" not in log.topics["/ft"].fields


def test_a_real_ecos_csv_with_string_columns(tmp_path):
    """The same with a CSV Ecos itself wrote for the Reference FMU Feedthrough (FMI 2.0)."""
    ecospy = pytest.importorskip("ecospy", reason="Ecos (ecospy, with libtbb12) is not installed")
    fmu = Path(__file__).resolve().parents[2].parent / "shared" / "reference-fmus" / "fmi2" / "Feedthrough.fmu"
    if not fmu.exists():
        pytest.skip(f"the Reference FMUs are not at {fmu.parent}")
    structure = ecospy.EcosSimulationStructure()
    structure.add_model("ft", str(fmu))
    sim = ecospy.EcosSimulation(structure=structure, step_size=0.1)
    sim.add_csv_writer(str(tmp_path / "out.csv"))
    sim.init()
    sim.step_until(0.3)
    sim.terminate()
    del sim
    assert "[STR]" in (tmp_path / "out.csv").read_text().splitlines()[0]
    code, out, err = in_process("logs", "import", tmp_path / "out.csv", "--format", "ecos", "-o", tmp_path / "e.mcap")
    assert code == 0, err
    assert "left out the string columns ft.String_output, ft.String_input" in err
    log = read_log(tmp_path / "e.mcap")
    assert log.signal("ft.time")[1].tolist()[:3] == [0.0, 0.1, 0.2]


def test_a_table_that_grows_while_it_is_read_is_refused(tmp_path):
    """A stream read beyond the size the file had when it was opened stops at the limit."""
    from orchestrator.errors import UserError
    from orchestrator.files import open_input

    path = tmp_path / "u.csv"
    path.write_bytes(b"x" * 1000)
    with open_input(path, "an input table", 1000) as f, open(path, "ab") as grow:
        grow.write(b"y" * 100)
        grow.flush()
        with pytest.raises(UserError, match="grew beyond 1,000 bytes while it was read"):
            f.read()


def test_a_table_from_a_zip_member_is_not_a_table(tmp_path):
    """An .mcap that is a zip archive is no log: one line, not a reader's traceback."""
    path = tmp_path / "u.mcap"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("x", "y")
    code, _, err = in_process(*table_run(tmp_path, path, 'topic = "/x"\n'))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
