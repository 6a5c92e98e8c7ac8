"""Hostile inputs of any size (issue 28): input tables, calibration data and imported results
from devices, FIFOs, folders, sparse files beyond the size limit, times the time base cannot
hold, steps that do not fit. Each is one line and exit 2, nothing left behind
(``tests/support/hostile.py``); and Ecos' string columns, which an import leaves out."""

from __future__ import annotations

import math
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.calibration.data import MAX_GRID
from orchestrator.cosim.tables.table import MAX_TABLE
from orchestrator.logs.importers import MAX_RESULTS
from orchestrator.logs.reader import read_log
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
