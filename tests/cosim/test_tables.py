"""Input tables (issue 9): ``[instances.X] table = "file.csv"`` or an MCAP log's topic, sampled on
the run's communication points, linear or held, typed from the data (the table FMU that
``export-ssp`` writes for them: ``tests/interop/test_table_fmu.py``).

Independent expectations: values computed by hand at and between breakpoints (an event row
with a repeated time included); fmpy's ``simulate_fmu(input=...)`` driving the Reference FMUs'
Feedthrough with the same table (fmpy sets the inputs at t_k and records after the step, so its
row k + 1 is our row k); Feedthrough's contract (its outputs are its inputs) for the String and
Binary columns fmpy cannot drive; the original run for a replayed log. Logs are read with the
mcap library and json alone (``benchmarks.reference_fmus``).
"""

from __future__ import annotations

import base64
import bisect
import csv
import hashlib
import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_fmus import REFERENCE_DIR, fmu_path, frictwin_run
from orchestrator.cli import main
from orchestrator.cosim.tables.table import read_table
from orchestrator.paths import SCENARIO_DIR

needs_reference = pytest.mark.skipif(
    not REFERENCE_DIR.exists(), reason=f"the Reference FMUs are not at {REFERENCE_DIR} (../shared/reference-fmus)"
)


def write_csv(path: Path, header: list[str], rows: list[list]) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    return path


def expected_hold(times: list[float], values: list, t: float):
    """The value a held table has at t: the last row at or before t (the right limit at an event)."""
    return values[bisect.bisect_right(times, t + 1e-12) - 1]


# -- semantics, by hand --------------------------------------------------------------------------

BREAKS = [
    [0.0, 0.0, "true", "a"],
    [0.3, 3.0, "false", "b"],
    [0.5, 1.0, "false", "c"],
    [0.5, 2.0, "true", "d"],
    [1.0, 0.0, "false", "e"],
]
SEMANTICS = """
stop_time = 1.0
step = 0.125
[instances.lin]
table = "u.csv"
[instances.held]
table = "u.csv"
interpolation = "hold"
"""


def test_linear_and_hold_at_and_between_breakpoints_and_at_an_event(tmp_path):
    """u: 0 -> 3 over [0, 0.3], 3 -> 1 over [0.3, 0.5], an event at 0.5 (1 then 2), 2 -> 0 over
    [0.5, 1]; the 0.3 breakpoint lies between communication points. Booleans and strings hold."""
    write_csv(tmp_path / "u.csv", ["time", "u", "b", "s"], BREAKS)
    run = frictwin_run(SEMANTICS, tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    t = [k * 0.125 for k in range(9)]
    linear = [0.0, 1.25, 2.5, 3 * 0.625 + 1 * 0.375, 2.0, 1.5, 1.0, 0.5, 0.0]
    held = [0.0, 0.0, 0.0, 3.0, 2.0, 2.0, 2.0, 2.0, 0.0]
    assert run.values("u", "/lin") == pytest.approx(linear, rel=1e-15, abs=1e-15)
    assert run.values("u", "/lin")[4] == 2.0 and run.values("u", "/lin")[3] == 2.25  # right limit; exact
    assert run.values("u", "/held") == held
    for topic in ("/lin", "/held"):
        assert run.values("b", topic) == [
            expected_hold([r[0] for r in BREAKS], [r[2] == "true" for r in BREAKS], x) for x in t
        ]
        assert run.values("s", topic) == [expected_hold([r[0] for r in BREAKS], [r[3] for r in BREAKS], x) for x in t]
    props = run.schemas["/lin"]["properties"]
    assert [props[n]["type"] for n in ("u", "b", "s")] == ["number", "boolean", "string"]
    meta = run.metadata["frictwin.run"]
    digest = hashlib.sha256((tmp_path / "u.csv").read_bytes()).hexdigest()
    assert meta["lin.path"] == str(tmp_path / "u.csv") and meta["lin.token"] == f"sha256:{digest}"
    assert (meta["lin.model"], meta["lin.fmi_version"], meta["held.interpolation"]) == ("Table", "table", "hold")


def test_sampling_edges_events_at_the_first_and_last_time_and_exact_breakpoints():
    from orchestrator.cosim.tables.table import Column, Table

    times = np.array([0, 0, 500, 1000, 1000], dtype=np.int64)
    table = Table(
        Path("x.csv"),
        times,
        {
            "u": Column("u", "Float64", np.array([9.0, 1.0, 2.0, 3.0, 7.0])),
            "z": Column("u", "Float64", np.array([-0.0, -0.0, 0.1, 0.3, 0.3])),
        },
        "",
    )
    got = table.sample(np.array([0, 250, 500, 750, 1000]))
    assert got["u"].tolist() == [1.0, 1.5, 2.0, 2.5, 7.0]  # right limits at both ends
    assert np.signbit(got["z"][0]) and got["z"][2] == 0.1  # a breakpoint's own value, -0.0 kept
    assert table.sample(np.array([250]), "hold")["u"].tolist() == [1.0]
    with pytest.raises(ValueError):
        table.sample(np.array([1001]))


def test_a_time_repeated_more_than_twice_is_an_event_from_its_first_to_its_last_row():
    """The FMI cross-check's _in.csv files repeat a time up to 4 times (MWORKS CoupledClutches):
    the first row is the left limit, the last the right limit, the rows between never hold."""
    from orchestrator.cosim.tables.table import Column, Table

    times = np.array([0, 500, 500, 500, 500, 1000], dtype=np.int64)
    table = Table(Path("x.csv"), times, {"u": Column("u", "Float64", np.array([0.0, 2.0, 90.0, 91.0, 4.0, 6.0]))}, "")
    assert table.sample(np.array([0, 250, 499, 500, 750, 1000]))["u"].tolist() == [
        0.0,
        1.0,
        499 * 2 / 500,
        4.0,
        5.0,
        6.0,
    ]
    assert table.sample(np.array([499, 500]), "hold")["u"].tolist() == [0.0, 4.0]


def test_types_come_from_the_data_or_are_declared(tmp_path):
    rows = [
        [0, 1, "true", "x", 7, 1, 300, "1", "00ff", 1, 0.1],
        [1, 2, "false", "y, z", -8, 0, 18446744073709551615, "0", "", 2, 0.2],
    ]
    write_csv(tmp_path / "t.csv", ["time", "f", "b", "s", "i8", "bb", "u64", "b01", "bin", "e", "f32"], rows)
    text = """stop_time = 1.0
step = 0.5
[instances.tab]
table = "t.csv"
[instances.tab.types]
i8 = "Int8"
bb = "Boolean"
u64 = "UInt64"
b01 = "Boolean"
bin = "Binary"
e = "Enumeration"
f32 = "Float32"
"""
    run = frictwin_run(text, tmp_path)
    assert run.returncode == 0, run.stderr
    props = run.schemas["/tab"]["properties"]
    assert {k: props[k]["type"] for k in ("f", "b", "s", "i8", "bb", "u64", "b01", "bin", "e", "f32")} == {
        "f": "number",
        "b": "boolean",
        "s": "string",
        "i8": "integer",
        "bb": "boolean",
        "u64": "integer",
        "b01": "boolean",
        "bin": "string",
        "e": "integer",
        "f32": "number",
    }
    assert props["bin"]["contentEncoding"] == "base64"
    assert run.values("f", "/tab") == [1.0, 1.5, 2.0]  # integers are numbers: interpolated
    assert run.values("i8", "/tab") == [7, 7, -8] and run.values("u64", "/tab") == [300, 300, 2**64 - 1]
    assert run.values("bb", "/tab") == [True, True, False] and run.values("b01", "/tab") == [True, True, False]
    assert run.values("s", "/tab") == ["x", "x", "y, z"]
    assert run.values("bin", "/tab") == [base64.b64encode(b"\x00\xff").decode()] * 2 + [""]
    f32 = [struct.unpack("f", struct.pack("f", v))[0] for v in (0.1, 0.2)]
    assert run.values("f32", "/tab") == [f32[0], struct.unpack("f", struct.pack("f", (f32[0] + f32[1]) / 2))[0], f32[1]]


# -- the Reference FMUs ---------------------------------------------------------------------------

#: breakpoints on communication points (fmpy steps to a discrete change between them, which would
#: shift its rows), an event at 0.5
TIMES = [0.0, 0.35, 0.5, 0.5, 1.0]
CONTINUOUS = {
    "Float64_continuous_input": [0.0, 1.5, -2.0, 4.0, 1e3],
    "Float32_continuous_input": [0.1, 0.2, 0.3, -0.4, 1e5],
}
DISCRETE = {
    "Float32_discrete_input": ("Float32", [-3.5, 0.1, 2.25, 7.0, 1.0]),
    "Float64_discrete_input": ("Float64", [-1e300, 2.5, 0.0, 1.0, 3.0]),
    "Int8_input": ("Int8", [-128, 127, 0, -1, 5]),
    "UInt8_input": ("UInt8", [0, 255, 1, 2, 3]),
    "Int16_input": ("Int16", [-32768, 32767, 0, 1, 2]),
    "UInt16_input": ("UInt16", [0, 65535, 1, 2, 3]),
    "Int32_input": ("Int32", [-2147483648, 2147483647, 0, 1, 2]),
    "UInt32_input": ("UInt32", [0, 4294967295, 1, 2, 3]),
    "Int64_input": ("Int64", [-9223372036854775808, 9223372036854775807, 0, -1, 1]),
    "UInt64_input": ("UInt64", [0, 18446744073709551615, 1, 2, 3]),
    "Boolean_input": ("Boolean", ["true", "false", "true", "false", "true"]),
    "String_input": ("String", ["a", 'ünï "q", x', "", "b", "c"]),
    "Binary_input": ("Binary", ["00ff", "", "666f6f", "01", "02"]),
    "Enumeration_input": ("Enumeration", [1, 2, 2, 1, 2]),
}
FMI2_INPUTS = (
    "Float64_continuous_input",
    "Float64_discrete_input",
    "Int32_input",
    "Boolean_input",
    "String_input",
    "Enumeration_input",
)
NUMPY = {
    "Float32": np.float32,
    "Float64": np.float64,
    "Int8": np.int8,
    "UInt8": np.uint8,
    "Int16": np.int16,
    "UInt16": np.uint16,
    "Int32": np.int32,
    "UInt32": np.uint32,
    "Int64": np.int64,
    "UInt64": np.uint64,
    "Boolean": np.bool_,
    "Enumeration": np.int64,
}


def feedthrough_scenario(tmp: Path, fmi: int, stop: float = 1.0, step: float = 0.05) -> str:
    """A linear table for the continuous inputs, a held one (declared types) for the others."""
    names = [n for n in CONTINUOUS if fmi == 3 or n in FMI2_INPUTS]
    write_csv(
        tmp / "cont.csv", ["time", *names], [[t, *(CONTINUOUS[n][i] for n in names)] for i, t in enumerate(TIMES)]
    )
    discrete = {n: v for n, v in DISCRETE.items() if fmi == 3 or n in FMI2_INPUTS}
    write_csv(
        tmp / "disc.csv", ["time", *discrete], [[t, *(v[1][i] for v in discrete.values())] for i, t in enumerate(TIMES)]
    )
    types = ", ".join(f'{n} = "{v[0]}"' for n, v in discrete.items())
    links = [f'  "cont.{n} -> ft.{n}",' for n in names] + [f'  "disc.{n} -> ft.{n}",' for n in discrete]
    return "\n".join(
        [
            f"stop_time = {stop}",
            f"step = {step}",
            "connections = [",
            *links,
            "]",
            "[instances.cont]",
            'table = "cont.csv"',
            *(['types = { Float32_continuous_input = "Float32" }'] if fmi == 3 else []),
            "[instances.disc]",
            'table = "disc.csv"',
            'interpolation = "hold"',
            f"types = {{ {types} }}",
            "[instances.ft]",
            f"fmu = {json.dumps(str(fmu_path('Feedthrough', fmi)))}",
            "",
        ]
    )


def fmpy_signals(fmi: int) -> np.ndarray:
    """The same tables as fmpy's input: a structured array, each input in its FMI type."""
    names = {
        **{n: "Float64" if n.startswith("Float64") else "Float32" for n in CONTINUOUS},
        **{n: v[0] for n, v in DISCRETE.items() if v[0] not in ("String", "Binary")},
    }
    names = {n: t for n, t in names.items() if fmi == 3 or n in FMI2_INPUTS}
    if fmi == 2:
        names = {n: {"Float32": "Float64"}.get(t, t) for n, t in names.items()}
    dtype = [("time", np.float64)] + [(n, NUMPY[t]) for n, t in names.items()]
    rows = []
    for i, t in enumerate(TIMES):
        row = [t]
        for n in names:
            value = CONTINUOUS[n][i] if n in CONTINUOUS else DISCRETE[n][1][i]
            row.append(value == "true" if isinstance(value, str) else value)
        rows.append(tuple(row))
    return np.array(rows, dtype=dtype)


@needs_reference
@pytest.mark.parametrize("fmi", [2, 3])
def test_feedthrough_driven_through_every_type_from_tables_equals_fmpy(fmi, tmp_path):
    from fmpy import simulate_fmu

    run = frictwin_run(feedthrough_scenario(tmp_path, fmi), tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    signals = fmpy_signals(fmi)
    outputs = [n.replace("_input", "_output") for n in signals.dtype.names[1:]]
    theirs = simulate_fmu(
        str(fmu_path("Feedthrough", fmi)),
        start_time=0.0,
        stop_time=1.0,
        output_interval=0.05,
        input=signals,
        output=outputs,
    )
    n = len(run.messages["/ft"])
    assert n == 21 and len(theirs) == n
    for out in outputs:
        ours = np.array(run.values(out, "/ft"), dtype=theirs[out].dtype)
        mine, fmpys = ours[:-1], theirs[out][1:]  # fmpy: the input set at t_k, seen after the step
        assert ours[0] == theirs[out][0], out
        if out.startswith("Float32"):
            np.testing.assert_allclose(mine, fmpys, rtol=1e-6, err_msg=out)  # fmpy interpolates in float32
        elif out.startswith("Float64"):
            np.testing.assert_allclose(mine, fmpys, rtol=1e-12, atol=1e-300, err_msg=out)
        else:
            assert np.array_equal(mine, fmpys), (out, mine, fmpys)
    t = [k * 0.05 for k in range(n)]
    for name, kind in (("String_input", "String"), ("Binary_input", "Binary")):
        if fmi == 2 and kind == "Binary":
            continue
        values = DISCRETE[name][1]
        want = values if kind == "String" else [base64.b64encode(bytes.fromhex(v)).decode() for v in values]
        assert run.values(name.replace("_input", "_output"), "/ft") == [expected_hold(TIMES, want, x) for x in t]
    props = run.schemas["/ft"]["properties"]
    assert props["Int64_output" if fmi == 3 else "Int32_output"]["type"] == "integer"


@needs_reference
def test_reference_fmus_with_inputs_are_driven_from_tables_in_the_cross_check_form(tmp_path):
    """Which Reference FMUs have inputs: Feedthrough (driven above and here, from a table in the
    cross-check's form: Real values written as integers and interpolated, an event, strings) and
    StateSpace, whose input is an FMI 3.0 array, which a table column (a scalar) cannot drive."""
    from fmpy import read_model_description, simulate_fmu

    with_inputs = sorted(
        {
            (p.stem, p.parent.name)
            for p in REFERENCE_DIR.glob("fmi*/*.fmu")
            if any(v.causality == "input" for v in read_model_description(str(p)).modelVariables)
        }
    )
    assert with_inputs == [("Clocks", "fmi3"), ("Feedthrough", "fmi2"), ("Feedthrough", "fmi3"), ("StateSpace", "fmi3")]
    rows = [[0, 3, 3, 1, "foo"], [1, 3, 3, 1, "foo"], [1, 2, 2, 1, "foo"], [2, 3, 3, 1, "bar"], [3, 3, 3, 2, "bar"]]
    write_csv(
        tmp_path / "Feedthrough_in.csv",
        ["time", "Float64_continuous_input", "Float64_discrete_input", "Int32_input", "String_input"],
        rows,
    )
    for fmi in (2, 3):
        text = "\n".join(
            [
                "stop_time = 3.0",
                "step = 0.25",
                "connections = [",
                *[f'  "inp.{n} -> ft.{n}",' for n in ("Float64_continuous_input", "Int32_input", "String_input")],
                "]",
                "[instances.inp]",
                'table = "Feedthrough_in.csv"',
                'types = { Int32_input = "Int32" }',
                "[instances.ft]",
                f"fmu = {json.dumps(str(fmu_path('Feedthrough', fmi)))}",
                "",
            ]
        )
        (tmp_path / f"fmi{fmi}").mkdir()
        shutil.copy(tmp_path / "Feedthrough_in.csv", tmp_path / f"fmi{fmi}")
        run = frictwin_run(text, tmp_path / f"fmi{fmi}")
        assert run.returncode == 0, run.stderr
        signals = np.array(
            [(r[0], r[1], r[3]) for r in rows],
            dtype=[("time", np.float64), ("Float64_continuous_input", np.float64), ("Int32_input", np.int32)],
        )
        theirs = simulate_fmu(
            str(fmu_path("Feedthrough", fmi)),
            stop_time=3.0,
            output_interval=0.25,
            input=signals,
            output=["Float64_continuous_output", "Int32_output"],
        )
        for out in ("Float64_continuous_output", "Int32_output"):
            assert run.values(out, "/ft")[:-1] == theirs[out][1:].tolist(), out
        assert run.values("Float64_continuous_output", "/ft")[4:9] == [2.0, 2.25, 2.5, 2.75, 3.0]
        assert run.values("String_output", "/ft") == ["foo"] * 8 + ["bar"] * 5
    text = "\n".join(
        [
            "stop_time = 1.0",
            'connections = ["inp.Float64_continuous_input -> ss.u"]',
            "[instances.inp]",
            'table = "Feedthrough_in.csv"',
            "[instances.ss]",
            f"fmu = {json.dumps(str(fmu_path('StateSpace', 3)))}",
            "",
        ]
    )
    assert "the shapes differ" in refused(tmp_path, text)
    clocks = (
        text.replace("ss.u", "ck.input2").replace("[instances.ss]", "[instances.ck]").replace("StateSpace", "Clocks")
    )
    assert "cannot drive a Int32 input" in refused(tmp_path, clocks)  # Clocks loads (tests/cosim/test_clocks.py)


# -- tables from logs ----------------------------------------------------------------------------


def test_an_observer_replayed_from_the_logged_plant_equals_the_closed_run(tmp_path):
    """t1-sine-ii (40 000 steps) recorded, then its /plant.x1 and /source.u replayed into a scenario
    of only the sensor and the observer: with the same (ordered) exchange every sample of the
    sensor and the observer is the same double as in the original run."""
    original = tmp_path / "orig"
    original.mkdir()
    closed = frictwin_run(SCENARIO_DIR.joinpath("t1-sine-ii.toml").read_text(), original)
    assert closed.returncode == 0, closed.stderr
    text = """stop_time = 40.0
step = 0.001
connections = ["plant.x1 -> sensor.x", "sensor.y -> observer.y", "source.u -> observer.u"]
[instances.plant]
table = "../orig/run.mcap"
topic = "/plant"
[instances.source]
table = "../orig/run.mcap"
topic = "source"
[instances.sensor]
model = "Sensor"
[instances.observer]
model = "IIObserverPendulum"
parameters = { k1 = 1.0, gamma1 = 1.0, gamma2 = 1.0, vartheta = 50.0 }
"""
    replay = frictwin_run(text, tmp_path / "replay")
    assert replay.returncode == 0 and replay.status == "completed", replay.stderr
    for topic in ("/sensor", "/observer", "/plant", "/source"):
        assert replay.messages[topic] == closed.messages[topic], topic
        assert np.array_equal(replay.times_ns[topic], closed.times_ns[topic])
    props = replay.schemas["/plant"]["properties"]
    assert props["x1"]["description"].endswith("[rad]")  # the log's description and unit carried over


def test_a_replay_keeps_the_exchange_order_or_shows_its_one_step_delay(tmp_path):
    """A Jacobi run replayed under Jacobi coupling is the same double for double; an ordered run
    replayed under Jacobi is one step late downstream of the table: Jacobi sets sensor.x from the
    table's output of the previous step, so the replayed sensor.y at t_k is the original's at
    t_(k-1) (this Sensor is noise-free: y = x)."""
    base = SCENARIO_DIR.joinpath("t1-sine-ii.toml").read_text().replace("stop_time = 40.0", "stop_time = 2.0")
    replay = """stop_time = 2.0
coupling = "jacobi"
connections = ["plant.x1 -> sensor.x", "sensor.y -> observer.y", "source.u -> observer.u"]
[instances.plant]
table = "../orig/run.mcap"
topic = "plant"
[instances.source]
table = "../orig/run.mcap"
topic = "source"
[instances.sensor]
model = "Sensor"
[instances.observer]
model = "IIObserverPendulum"
parameters = { k1 = 1.0, gamma1 = 1.0, gamma2 = 1.0, vartheta = 50.0 }
"""
    jacobi = frictwin_run(base, tmp_path / "orig", "--coupling", "jacobi")
    again = frictwin_run(replay, tmp_path / "replay")
    assert jacobi.returncode == 0 and again.returncode == 0, again.stderr
    assert again.messages["/observer"] == jacobi.messages["/observer"]
    ordered = frictwin_run(base, tmp_path / "orig")
    late = frictwin_run(replay, tmp_path / "replay")
    y, y_late = ordered.values("y", "/sensor"), late.values("y", "/sensor")
    assert y_late[1:] == y[:-1] and y_late != y


@needs_reference
def test_a_log_of_every_type_drives_another_feedthrough_exactly(tmp_path):
    """The FMI 3.0 Feedthrough run above, its /ft topic replayed through a table into a second
    Feedthrough: the log's types (integer, boolean, string, base64 Binary; Float32 declared)
    arrive exactly, and b's outputs equal a's."""
    first = frictwin_run(feedthrough_scenario(tmp_path, 3), tmp_path)
    assert first.returncode == 0, first.stderr
    outs = [n.replace("_input", "_output") for n in [*CONTINUOUS, *DISCRETE]]
    types = {
        o: DISCRETE[o.replace("_output", "_input")][0]
        for o in outs
        if o.replace("_output", "_input") in DISCRETE
        and DISCRETE[o.replace("_output", "_input")][0] not in ("Float64", "Boolean", "String", "Binary")
    }
    types["Float32_continuous_output"] = "Float32"
    text = "\n".join(
        [
            "stop_time = 1.0",
            "step = 0.05",
            "connections = [",
            *[f'  "a.{o} -> b.{o.replace("_output", "_input")}",' for o in outs],
            "]",
            "[instances.a]",
            'table = "../run.mcap"',
            'topic = "/ft"',
            'interpolation = "hold"',
            "types = { " + ", ".join(f'{k} = "{v}"' for k, v in types.items()) + " }",
            "[instances.b]",
            f"fmu = {json.dumps(str(fmu_path('Feedthrough', 3)))}",
            "",
        ]
    )
    second = frictwin_run(text, tmp_path / "replay")
    assert second.returncode == 0, second.stderr
    assert second.messages["/b"] == first.messages["/ft"]


# -- refusals -------------------------------------------------------------------------------------


def refused(tmp: Path, text: str, *options: str, command: str = "run", capsys=None) -> str:
    """The one line ``frictwin`` prints for a mistake (exit code 2), run in this process."""
    import contextlib
    import io

    path = tmp / "bad.toml"
    path.write_text(text)
    out = tmp / ("bad.ssp" if command == "export-ssp" else "bad.mcap")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main([command, str(path), "-o", str(out), *options])
    message = err.getvalue()
    assert code == 2 and message.count("\n") == 1 and message.startswith("frictwin: error: "), message
    return message


ONE = 'stop_time = 1.0\nstep = 0.1\n[instances.src]\ntable = "t.csv"\n'
CASES = [
    ("time,u\n0,1\n0.5,2\n0.4,3\n1,0\n", ONE, "t.csv: line 4: time 0.4 s is before the previous time 0.5 s"),
    ("time,u\n0,1\n0.5,2\n", ONE, "t.csv: the table ends at 0.5 s; it must cover the run from 0.0 to 1.0 s"),
    ("time,u\n0.1,1\n1,2\n", ONE, "t.csv: the table starts at 0.1 s"),
    ("time,u\n0,1\nabc,2\n1,2\n", ONE, "t.csv: line 3: time column 'time': 'abc' is not a number"),
    ("time,u\n0,1\n0.5\n1,2\n", ONE, "t.csv: line 3: 1 cells, the header has 2"),
    ("", ONE, "t.csv: empty"),
    ("time,u\n", ONE, "t.csv: no data rows after the header"),
    ("time\n0\n", ONE, "t.csv: line 1: expected a time column and at least one named column"),
    ("time,u,u\n0,1,2\n1,2,3\n", ONE, "t.csv: line 1: column 'u' appears twice"),
    ("time,u\n0,1\n0.5,nan\n1,2\n", ONE, "column 'u' (Float64): line 3: 'nan' is not a number"),
    ("time,u\n0,1\n1,9007199254740993\n", ONE, "line 3: the integer 9007199254740993 is not exact as a Float64"),
    ("time,u\n0,1\n0.5,2\n0.5000000001,3\n1,2\n", ONE, "line 4: time 0.5000000001 is less than 1 ns after 0.5"),
    ("time,k\n0,1\n1,300\n", ONE + 'types = { k = "Int8" }\n', "column 'k' (Int8): line 3: '300' is out of the range"),
    (
        "time,k\n0,1\n1,2\n",
        ONE + 'types = { q = "Int8" }\n',
        "types.q: ",
    ),
    ("time,k\n0,1\n1,2\n", ONE + 'types = { k = "Int9" }\n', "types.k: 'Int9' is not a table type"),
    ("time,k\n0,1\n1,2\n", ONE + "types = { k = 3 }\n", "instances.src.types.k: expected a type name"),
    ("time,k\n0,1\n1,2\n", ONE + 'model = "Sensor"\n', "instances.src: give exactly one of 'model'"),
    ("time,k\n0,1\n1,2\n", ONE + 'interpolation = "cubic"\n', "instances.src.interpolation: expected one of linear"),
    ("time,k\n0,1\n1,2\n", ONE + 'topic = "/x"\n', "'topic' applies to MCAP logs only"),
    ("time,k\n0,1\n1,2\n", ONE + "parameters = { a = 1 }\n", "instances.src: unknown field 'parameters'"),
    ("time,k\n0,1\n1,2\n", ONE.replace("t.csv", "missing.csv"), "missing.csv: no such file"),
]


@pytest.mark.parametrize("data,text,message", CASES, ids=[c[2][:40] for c in CASES])
def test_a_bad_table_is_refused_in_one_line_naming_the_file_and_the_row(data, text, message, tmp_path):
    (tmp_path / "t.csv").write_text(data)
    assert message in refused(tmp_path, text)


def test_more_refusals_logs_types_and_the_run(tmp_path):
    (tmp_path / "t.csv").write_text("time,s,u\n0,a,1\n1,b,2\n")
    connected = (
        ONE.replace("[instances.src]", 'connections = ["src.s -> sensor.x"]\n[instances.src]')
        + '[instances.sensor]\nmodel = "Sensor"\n'
    )
    assert "src.s (String) -> sensor.x (Float64): a String output cannot drive a Float64 input" in refused(
        tmp_path, connected
    )
    assert "the table ends at 1.0 s; it must cover the run from 0.0 to 2.0 s" in refused(
        tmp_path, ONE, "--stop-time", "2"
    )
    assert "instances.src.parameters.u: Table has no parameter 'u'" in refused(tmp_path, ONE, "--set", "src.u=3")
    (tmp_path / "log").mkdir()
    shutil.copy(tmp_path / "t.csv", tmp_path / "log")
    assert frictwin_run(ONE, tmp_path / "log").returncode == 0  # a log to read tables from
    log = ONE.replace('"t.csv"', '"log/run.mcap"')
    assert 'is an MCAP log: give the topic to read (topic = "/plant")' in refused(tmp_path, log)
    assert "no topic /nope (topics: /src)" in refused(tmp_path, log + 'topic = "/nope"\n')
    assert "field 's': a string field cannot be read as Int8" in refused(
        tmp_path, log + 'topic = "/src"\ntypes = { s = "Int8" }\n'
    )
    data = (tmp_path / "log" / "run.mcap").read_bytes()
    (tmp_path / "log" / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    assert "a table reads complete logs only" in refused(
        tmp_path, log.replace("run.mcap", "cut.mcap") + 'topic = "/src"\n'
    )


def test_a_refusal_through_the_command_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "t.csv").write_text("time,u\n0,1\n0.5,2\n0.4,3\n1,0\n")
    run = frictwin_run(ONE, tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert "instances.src.table: " in run.stderr and "t.csv: line 4" in run.stderr


def test_read_table_is_the_one_reader_for_other_roles(tmp_path):
    """What the calibration builds on: read_table gives typed columns and the checks in one call."""
    write_csv(tmp_path / "u.csv", ["time", "u", "b", "s"], BREAKS)
    table = read_table(tmp_path / "u.csv")
    assert table.times_ns.tolist() == [0, 300_000_000, 500_000_000, 500_000_000, 1_000_000_000]
    assert {n: c.type for n, c in table.columns.items()} == {"u": "Float64", "b": "Boolean", "s": "String"}
    table.check_covers(0, 1_000_000_000, "where")
