"""Every FMI type through ``frictwin run``: set from the scenario, exchanged, recorded exactly;
connections of equal types or widened into a float, the rest refused; what a channel cannot
hold; bad values and bad FMUs refused in one line (exit 2).

Independent expectations: Feedthrough's outputs are its inputs (the Reference FMU's contract),
fmpy's ``simulate_fmu`` with the same start values, Python's own float32 rounding, base64 and
JSON; the logs are read with the mcap library and json alone.
"""

from __future__ import annotations

import base64
import json
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_fmus import REFERENCE_DIR, fmpy_run, fmu_path, frictwin_run, scenario, toml_value
from orchestrator.paths import FMU_DIR

pytestmark = pytest.mark.skipif(
    not REFERENCE_DIR.exists(), reason=f"the Reference FMUs are not at {REFERENCE_DIR} (../shared/reference-fmus)"
)

TEXT = 'ünïcödé "quoted" \\ 100% {x}'
INPUTS3 = {
    "Float32_continuous_input": 0.1,
    "Float32_discrete_input": -3.5,
    "Float64_continuous_input": 2.5,
    "Float64_discrete_input": -1e300,
    "Int8_input": -128,
    "UInt8_input": 255,
    "Int16_input": -32768,
    "UInt16_input": 65535,
    "Int32_input": -2147483648,
    "UInt32_input": 4294967295,
    "Int64_input": -9223372036854775808,
    "UInt64_input": 18446744073709551615,
    "Boolean_input": True,
    "String_input": TEXT,
    "Binary_input": "00ff10",
    "Enumeration_input": "Option 2",
}
INPUTS2 = {
    "Float64_continuous_input": 2.5,
    "Float64_discrete_input": -1e300,
    "Int32_input": -2147483648,
    "Boolean_input": True,
    "String_input": TEXT,
    "Enumeration_input": 2,
}
SCHEMA = {"Float32": "number", "Float64": "number", "Boolean": "boolean", "String": "string", "Binary": "string"}


def expected(name: str, value):
    """What Feedthrough's output of an input set to ``value`` reads in the log."""
    if name.startswith("Float32"):
        return struct.unpack("f", struct.pack("f", value))[0]  # the float32, widened exactly
    if name.startswith("Binary"):
        return base64.b64encode(bytes.fromhex(value)).decode()
    if name.startswith("Enumeration"):
        return 2
    return value


@pytest.mark.parametrize("fmi", [2, 3])
def test_feedthrough_records_every_type_exactly(fmi, tmp_path):
    inputs = INPUTS3 if fmi == 3 else INPUTS2
    path = fmu_path("Feedthrough", fmi)
    run = frictwin_run(scenario(path, 0.5, parameters=inputs), tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    props = run.schemas["/m"]["properties"]
    for name, value in inputs.items():
        out = name.replace("_input", "_output")
        kind = name.split("_")[0]
        assert props[out]["type"] == SCHEMA.get(kind, "integer"), out
        assert all(v == expected(name, value) and type(v) is type(expected(name, value)) for v in run.values(out)), (
            out,
            run.values(out)[0],
        )
    if fmi == 3:
        assert props["Binary_output"]["contentEncoding"] == "base64"
    assert run.metadata["frictwin.run"]["m.interface"] == "co-simulation"
    # fmpy, given the same start values, records the same for every type it records
    fmpy_values = {k: 2 if k.startswith("Enum") else v for k, v in inputs.items()}
    theirs = fmpy_run(path, 0.5, start_values=fmpy_values)
    for out in theirs.dtype.names[1:]:
        assert np.array_equal(np.array(run.values(out), dtype=theirs[out].dtype), theirs[out]), out


def test_typed_values_travel_through_connections_and_widen_into_floats(tmp_path):
    """FMI 3.0 Feedthrough a -> b for every type (b's outputs are a's inputs in the same sample,
    ordered coupling); an FMI 2.0 Feedthrough's Boolean, Int32, String and Enumeration into FMI 3.0
    inputs; Int32, UInt64 and Float32 widened into Float64 inputs of a third instance."""
    a, c2 = fmu_path("Feedthrough", 3), fmu_path("Feedthrough", 2)
    names = [n.replace("_input", "") for n in INPUTS3]
    text = (
        "\n".join(
            [
                "stop_time = 0.2",
                "connections = [",
                *[f'  "a.{n}_output -> b.{n}_input",' for n in names],
                *[f'  "f2.{n}_output -> c.{n}_input",' for n in ("Boolean", "Int32", "String", "Enumeration")],
                '  "a.Int32_output -> c.Float64_continuous_input",',
                '  "a.UInt64_output -> c.Float64_discrete_input",',
                '  "a.Float32_continuous_output -> w.Float64_continuous_input",',
                "]",
                "[instances.a]",
                f"fmu = {json.dumps(str(a))}",
                "parameters = { " + ", ".join(f"{k} = {toml_value(v)}" for k, v in INPUTS3.items()) + " }",
                "[instances.b]",
                f"fmu = {json.dumps(str(a))}",
                "[instances.c]",
                f"fmu = {json.dumps(str(a))}",
                "[instances.w]",
                f"fmu = {json.dumps(str(a))}",
                "[instances.f2]",
                f"fmu = {json.dumps(str(c2))}",
                "parameters = { " + ", ".join(f"{k} = {toml_value(v)}" for k, v in INPUTS2.items()) + " }",
            ]
        )
        + "\n"
    )
    run = frictwin_run(text, tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    for name, value in INPUTS3.items():
        out = name.replace("_input", "_output")
        assert run.values(out, "/b") == run.values(out, "/a"), out
        assert run.values(out, "/b")[0] == expected(name, value)
    for n in ("Boolean", "Int32", "String", "Enumeration"):
        assert run.values(f"{n}_output", "/c")[0] == expected(f"{n}_input", INPUTS2[f"{n}_input"])
    assert run.values("Float64_continuous_output", "/c")[0] == -2147483648.0
    assert run.values("Float64_discrete_output", "/c")[0] == float(18446744073709551615)
    assert run.values("Float64_continuous_output", "/w")[0] == expected("Float32_continuous_input", 0.1)


def crafted(source: Path, directory: Path, name: str, replace: list[tuple[str, str]]) -> Path:
    """A copy of an FMU whose modelDescription.xml has the given text replacements."""
    out = directory / name
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in replace:
                    assert old in text, old
                    text = text.replace(old, new)
                data = text.encode()
            zout.writestr(item, data)
    return out


def one_line_error(run, *parts: str) -> str:
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    assert lines[0].startswith("frictwin: error: ")
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


REFUSED = [  # (source, target, what the message says)
    (
        "a.Boolean_output",
        "b.Float64_continuous_input",
        "a.Boolean_output (Boolean) -> b.Float64_continuous_input "
        "(Float64): a Boolean output cannot drive a Float64 input",
    ),
    ("a.Float64_continuous_output", "b.Int32_input", "(Float64) -> b.Int32_input (Int32)"),
    ("a.Float64_continuous_output", "b.Float32_continuous_input", "(Float64) -> b.Float32_continuous_input (Float32)"),
    ("a.Int64_output", "b.Int32_input", "a.Int64_output (Int64) -> b.Int32_input (Int32)"),
    ("a.String_output", "b.Binary_input", "(String) -> b.Binary_input (Binary)"),
    ("a.Enumeration_output", "b.Float64_continuous_input", "(Enumeration) -> b.Float64_continuous_input"),
    (
        "s.y",
        "b.Float64_continuous_input",
        "s.y (Float64[3]) -> b.Float64_continuous_input (Float64): the shapes differ",
    ),
]


@pytest.mark.parametrize(("source", "target", "message"), REFUSED, ids=[r[0] + "-" + r[1] for r in REFUSED])
def test_other_connections_are_refused_naming_both_ends(source, target, message, tmp_path):
    ft, ss = fmu_path("Feedthrough", 3), fmu_path("StateSpace", 3)
    text = (
        f'connections = ["{source} -> {target}"]\n[instances.a]\nfmu = {json.dumps(str(ft))}\n'
        f"[instances.b]\nfmu = {json.dumps(str(ft))}\n[instances.s]\nfmu = {json.dumps(str(ss))}\n"
    )
    one_line_error(frictwin_run(text, tmp_path), "connections[0]: ", message)


def test_transformations_apply_to_float_inputs_only(tmp_path):
    ft = fmu_path("Feedthrough", 3)
    text = (
        f'connections = [{{ from = "a.Int32_output", to = "b.Int32_input", factor = 2.0 }}]\n'
        f"[instances.a]\nfmu = {json.dumps(str(ft))}\n[instances.b]\nfmu = {json.dumps(str(ft))}\n"
    )
    one_line_error(frictwin_run(text, tmp_path), "factor, offset, noise and quantum apply to scalar Float inputs")


BAD_VALUES = [
    ({"Boolean_input": 1}, "instances.m.parameters.Boolean_input: Boolean_input is a Boolean, expected true or false"),
    ({"Int8_input": 300}, "Int8_input is an Int8: 300 is out of range (-128..127)"),
    ({"UInt64_input": -1}, "UInt64_input is an UInt64: -1 is out of range"),
    ({"Int32_input": 0.5}, "Int32_input is an integer parameter, got 0.5"),
    ({"Binary_input": "zz"}, "Binary_input is a Binary, expected its bytes as a hex string"),
    ({"Enumeration_input": 5}, "Enumeration_input: 5 is not an item of its enumeration (Option 1 = 1, Option 2 = 2)"),
    ({"String_input": 5}, "String_input is a String, expected a string, got 5"),
    ({"Float64_continuous_input": "x"}, "Float64_continuous_input: expected a number, got 'x'"),
    ({"Float64_continuous_output": 1.0}, "Feedthrough has no parameter 'Float64_continuous_output'"),
]


@pytest.mark.parametrize(("values", "message"), BAD_VALUES, ids=[next(iter(v)) for v, _ in BAD_VALUES])
def test_a_value_of_the_wrong_type_is_refused_in_one_line(values, message, tmp_path):
    one_line_error(frictwin_run(scenario(fmu_path("Feedthrough", 3), 0.1, parameters=values), tmp_path), message)


def test_array_values_must_match_the_shape(tmp_path):
    ss = fmu_path("StateSpace", 3)
    one_line_error(
        frictwin_run(scenario(ss, 0.1, parameters={"A": [1.0, 2.0]}), tmp_path),
        "instances.m.parameters.A: A (Float64[3x3]) has 9 elements, got 2",
    )
    one_line_error(
        frictwin_run(scenario(ss, 0.1, parameters={"A": [[1.0, 2.0]] * 3}), tmp_path),
        "A has shape [3, 3], got nested lists of shape [3, 2]",
    )
    one_line_error(
        frictwin_run(scenario(ss, 0.1, parameters={"x0": 1.0}), tmp_path),
        "x0 is an array (Float64[3]), expected a list",
    )


def test_set_takes_typed_values(tmp_path):
    run = frictwin_run(
        scenario(fmu_path("Feedthrough", 3), 0.1),
        tmp_path,
        "--set",
        'm.String_input="set"',
        "--set",
        "m.Boolean_input=true",
        "--set",
        "m.Int64_input=-9223372036854775807",
        "--set",
        "m.UInt64_input=18446744073709551615",
        "--set",
        'm.Binary_input="0a0b"',
    )
    assert run.returncode == 0, run.stderr
    last = run.messages["/m"][-1]
    assert (
        last["String_output"],
        last["Boolean_output"],
        last["Int64_output"],
        last["UInt64_output"],
        last["Binary_output"],
    ) == ("set", True, -9223372036854775807, 18446744073709551615, "Cgs=")
    one_line_error(
        frictwin_run(scenario(fmu_path("Feedthrough", 3), 0.1), tmp_path, "--set", "m.String_input=set"),
        "--set 'm.String_input=set': 'set' is not a number",
    )


def test_what_a_channel_cannot_hold_is_said_or_refused(tmp_path):
    """An output named t (the messages' time field) is left out with a one-line note by default
    and refused when asked for; a name with quotes, a backslash and a percent sign is a JSON key."""
    d3 = fmu_path("Dahlquist", 3)
    odd = 'x "q" \\ 100%'
    named_t = crafted(d3, tmp_path, "t.fmu", [('name="x"', 'name="t"')])
    strange = crafted(d3, tmp_path, "odd.fmu", [('name="x"', 'name="x &quot;q&quot; \\ 100%"')])
    run = frictwin_run(scenario(named_t, 0.1), tmp_path / "t")
    assert run.returncode == 0, run.stderr
    assert run.stderr.strip() == "frictwin: note: not recorded: m.t (its name is the messages' time field 't')"
    assert "/m" not in run.messages  # nothing else to record
    one_line_error(
        frictwin_run(scenario(named_t, 0.1, record=["t"]), tmp_path / "t2"),
        "record.m: t (Float64) cannot be recorded: its name is the messages' time field 't'",
    )
    run = frictwin_run(scenario(strange, 0.1, record=[odd, "k"]), tmp_path / "odd")
    assert run.returncode == 0, run.stderr
    assert run.values(odd)[0] == 1.0 and set(run.schemas["/m"]["properties"]) == {"t", odd, "k"}


def test_an_empty_record_list_records_nothing_of_that_instance(tmp_path):
    text = (
        f"stop_time = 0.1\n[instances.a]\nfmu = {json.dumps(str(fmu_path('Dahlquist', 2)))}\n"
        f'[instances.b]\nfmu = {json.dumps(str(fmu_path("Dahlquist", 3)))}\n[record]\na = []\nb = ["x"]\n'
    )
    run = frictwin_run(text, tmp_path)
    assert run.returncode == 0 and set(run.messages) == {"/b"} and len(run.messages["/b"]) == 101, run.stderr
    run = frictwin_run(text.replace('b = ["x"]', "b = []"), tmp_path / "none")
    assert run.returncode == 0 and run.status == "completed" and not run.messages, run.stderr


def test_an_invalid_model_description_is_refused_naming_the_variable(tmp_path):
    for fmi, kind in ((2, "Real"), (3, "Float64")):
        bad = crafted(
            fmu_path("Dahlquist", fmi), tmp_path, f"bad{fmi}.fmu", [('causality="output"', 'causality="outptu"')]
        )
        one_line_error(
            frictwin_run(scenario(bad, 0.1), tmp_path / str(fmi)),
            f"bad{fmi}.fmu: invalid modelDescription.xml: variable 'x' ({kind}):",
            "'outptu'",
        )


def test_interface_and_tolerance_fields(tmp_path):
    ours = FMU_DIR / "fmi2" / "Pendulum.fmu"
    one_line_error(
        frictwin_run(scenario(FMU_DIR / "fmi2" / "Sensor.fmu", 0.1, interface="model-exchange"), tmp_path),
        "instances.m.interface: ",
        "has no model-exchange interface (it has co-simulation)",
    )
    one_line_error(
        frictwin_run(scenario(ours, 0.1, interface="sideways"), tmp_path),
        "instances.m.interface: expected one of co-simulation, model-exchange, scheduled-execution, got 'sideways'",
    )
    one_line_error(
        frictwin_run(scenario(ours, 0.1, tolerance=-1.0), tmp_path),
        "instances.m.tolerance: expected a positive tolerance, got -1.0",
    )


def test_an_interface_without_its_slave_class_is_refused_in_one_line(monkeypatch):
    from orchestrator.cosim.slaves import loading
    from orchestrator.errors import UserError

    monkeypatch.setitem(loading.SLAVES, (2, "model-exchange"), "orchestrator.cosim.no_such_module:Slave")
    with pytest.raises(UserError, match="instances.m.fmu: FMI 2.0 model exchange import is not available"):
        loading.open_fmu("m", fmu_path("Dahlquist", 2), "instances.m.fmu", interface="model-exchange")


def test_the_tolerance_reaches_a_co_simulation_fmu(tmp_path):
    """Our Pendulum FMU integrates under the importer's tolerance when its max_tolerance allows
    it: with tolerance = 1e-4 it equals its Python implementation stepped by hand at that
    tolerance, bit for bit, and differs from the default (1e-10)."""
    from components import stepper

    params = {"x1_start": 1.0, "vartheta": 50.0, "max_tolerance": 1.0}
    runs = {
        tol: frictwin_run(
            scenario(FMU_DIR / "fmi2" / "Pendulum.fmu", 1.0, tolerance=tol, parameters=params, record=["x1"]),
            tmp_path / str(tol),
        )
        for tol in (1e-4, None)
    }
    assert all(r.returncode == 0 for r in runs.values())
    assert runs[1e-4].metadata["frictwin.run"]["m.tolerance"] == "0.0001"
    plant = stepper("Pendulum", "plant")
    for k, v in params.items():
        plant.set(k, v)
    plant.initialize(0.0, tolerance=1e-4)
    by_hand = [plant.get("x1")]
    for k in range(1000):
        plant.do_step(k * 1_000_000 / 1e9, 1e-3)
        by_hand.append(plant.get("x1"))
    assert runs[1e-4].values("x1") == by_hand
    assert runs[None].values("x1") != by_hand


def test_declared_integer_boolean_and_string_outputs_through_the_master(tmp_path, monkeypatch):
    """The declaration of tests/components/test_declared_types.py (no shipped model has these types) as an FMI
    2.0 FMU driving an FMI 3.0 FMU and its Python implementation: Int32, Boolean, String and
    Float64 outputs into inputs, every output recorded with its JSON type, the values computed here."""
    import components
    from components.core.fmu_build import build_all
    from components.core.fmu_build import fmu_path as built
    from orchestrator import run_scenario
    from orchestrator.cosim.run import scenario as sc
    from tests.components.test_declared_types import NAME, declaration

    build_all(tmp_path, components=[declaration()])
    monkeypatch.setattr(components, "load", lambda name: declaration())
    links = [("x_floor", "n"), ("above", "enable"), ("echo", "word"), ("gated", "x")]
    s = sc.from_dict(
        {
            "stop_time": 0.01,
            "connections": [f"a.{o} -> {t}.{i}" for o, i in links for t in ("b", "c")],
            "instances": {
                "a": {
                    "fmu": str(built(tmp_path, NAME, 2)),
                    "parameters": {"x": 0.7, "n": 5, "enable": True, "word": "hi"},
                },
                "b": {"fmu": str(built(tmp_path, NAME, 3)), "parameters": {"threshold": 0.9}},
                "c": {"model": NAME, "implementation": "python", "parameters": {"threshold": 0.9}},
            },
        }
    )
    result = run_scenario(s, tmp_path / "typed.mcap")
    assert result.completed, result.message
    from benchmarks.reference_fmus import Run, read_mcap

    run = read_mcap(tmp_path / "typed.mcap", Run(0, "", ""))
    a = {"x_floor": 2, "combined": 8, "above": True, "both": True, "gated": 0.7, "echo": "frictwin", "status": "above"}
    b = {
        "x_floor": 2,
        "combined": 5,
        "above": False,
        "both": False,
        "gated": 0.7,
        "echo": "frictwin",
        "status": "frictwin",
    }  # not above, enabled: the word, which is a's label
    for topic, want in (("/a", a), ("/b", b), ("/c", b)):
        props = run.schemas[topic]["properties"]
        assert [props[k]["type"] for k in ("x_floor", "above", "gated", "echo")] == [
            "integer",
            "boolean",
            "number",
            "string",
        ]
        for k, v in want.items():
            assert all(m[k] == v and type(m[k]) is type(v) for m in run.messages[topic]), (topic, k)
        assert [m["half_steps"] for m in run.messages[topic]] == [k // 2 for k in range(11)]


def test_arrays_of_the_same_shape_connect_element_by_element(tmp_path):
    """StateSpace a's output y (Float64[3]) drives b's input u (Float64[3]): in each sample b.u is
    a.y (ordered coupling), and b's state follows its Euler recursion with that input."""
    ss = fmu_path("StateSpace", 3)
    text = (
        f'stop_time = 0.5\nconnections = ["a.y -> b.u"]\n[instances.a]\nfmu = {json.dumps(str(ss))}\n'
        f'[instances.b]\nfmu = {json.dumps(str(ss))}\n[record]\na = ["y"]\nb = ["u", "x"]\n'
    )
    run = frictwin_run(text, tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    y, u, x = (np.array(run.values(n, t)) for n, t in (("y", "/a"), ("u", "/b"), ("x", "/b")))
    assert y.shape == u.shape == x.shape == (501, 3) and np.array_equal(u, y)
    expected = np.zeros(3)  # A = B = I: x' = x + u, one Euler step of 1 ms per communication step
    for k in range(500):
        expected = expected + 1e-3 * (expected + u[k])
        assert np.allclose(x[k + 1], expected, rtol=1e-12, atol=0), k
