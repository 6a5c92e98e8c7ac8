"""Integer, Boolean, String and Enumeration variables, declared here (no shipped model has all):
built into FMI 2.0 and 3.0 FMUs, read and written through fmpy with each type's own FMI call, and
checked against the Python stepper (bit for bit) and against values computed in the test."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest
import sympy as sp
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from components.core.declare import Component
from components.core.fmu_build import build_all, fmu_path
from components.core.stepper import StepError, Stepper
from tests.support.harness import Fmu

NAME = "TypedVariables"
STEPS = 240


def declaration() -> Component:
    c = Component(NAME, "Integer, Boolean, String and Enumeration variables")
    x = c.input("x", "", "A real input")
    n = c.input("n", "", "A bounded integer input", type="Integer", min=-100, max=100)
    enable = c.input("enable", "", "A boolean input", type="Boolean")
    word = c.input("word", "", "A string input", type="String")
    label = c.parameter("label", "frictwin", "", "A string parameter", type="String")
    mode = c.parameter("mode", "sum", "", "How n and count combine", items={"sum": "n + count", "product": "n count"})
    count = c.parameter("count", 3, "", "A bounded integer parameter", type="Integer", min=0, max=10)
    threshold = c.parameter("threshold", 0.5, "", "A bounded real parameter", min=0.0)
    steps = c.state("steps", 0, "", "Steps taken")
    c.next(steps, steps + 1)
    c.output("x_floor", sp.floor(count * x), "", "floor(count x)", type="Integer")
    c.output(
        "combined",
        sp.Piecewise((n + count, sp.Eq(mode, 0)), (n * count, True)),
        "",
        "n + count or n count, by mode",
        type="Integer",
    )
    c.output("half_steps", sp.floor(steps / 2), "", "Steps taken, halved", type="Integer")
    above = c.output("above", x > threshold, "", "x > threshold", type="Boolean")
    c.output("both", sp.And(x > threshold, sp.Eq(enable, 1)), "", "x > threshold and enable", type="Boolean")
    c.output("gated", enable * x, "", "x if enable, else 0")
    c.output("echo", label, "", "The label", type="String")
    c.output(
        "status",
        [("above", sp.Eq(above, 1)), ("off", sp.Eq(enable, 0)), (word, True)],
        "",
        "above, else off unless enabled, else the word",
        type="String",
    )
    return c


OUTPUTS = ["x_floor", "combined", "half_steps", "above", "both", "gated", "echo", "status"]
TYPES = {
    2: {
        "x": "Real",
        "n": "Integer",
        "enable": "Boolean",
        "word": "String",
        "label": "String",
        "mode": "Enumeration",
        "count": "Integer",
        "threshold": "Real",
        "x_floor": "Integer",
        "above": "Boolean",
        "gated": "Real",
        "echo": "String",
    },
    3: {
        "x": "Float64",
        "n": "Int32",
        "enable": "Boolean",
        "word": "String",
        "label": "String",
        "mode": "Enumeration",
        "count": "Int32",
        "threshold": "Float64",
        "x_floor": "Int32",
        "above": "Boolean",
        "gated": "Float64",
        "echo": "String",
    },
}
#: the fmpy accessor of each type (Enumeration: Integer in FMI 2, Int64 in FMI 3)
ACCESSOR = {
    2: {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"},
    3: {"Float64": "Float64", "Int32": "Int32", "Enumeration": "Int64", "Boolean": "Boolean", "String": "String"},
}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[int, Path]:
    out = tmp_path_factory.mktemp("typed")
    assert [b.rebuilt for b in build_all(out, components=[declaration()])] == [True, True]
    return {fmi: fmu_path(out, NAME, fmi) for fmi in (2, 3)}


class Slave:
    """An FMU instance addressed by variable name, each type through its own FMI call."""

    def __init__(self, path: Path, fmi: int) -> None:
        instance = Fmu(NAME, fmi, path=path)  # instantiated, in initialization mode, logging
        self.fmi, self.fmu, self.messages, self.vars = fmi, instance.slave, instance.messages, instance.vars

    def _call(self, verb: str, name: str, accessor: str | None = None):
        variable = self.vars[name]
        return getattr(self.fmu, verb + (accessor or ACCESSOR[self.fmi][variable.type])), [variable.valueReference]

    def set(self, name: str, value, accessor: str | None = None) -> None:
        setter, vr = self._call("set", name, accessor)
        setter(vr, [value])

    def get(self, name: str, accessor: str | None = None):
        getter, vr = self._call("get", name, accessor)
        value = getter(vr)[0]
        kind = self.vars[name].type
        if kind == "String":
            return value.decode() if isinstance(value, bytes) else value
        return bool(value) if kind == "Boolean" else value


def _bits(value) -> object:
    """Exact identity: floats by their bits, everything else by value and type."""
    return struct.pack("<d", value) if isinstance(value, float) else (type(value), value)


def _inputs(k: int) -> dict:
    return {"x": 1.3 * math.sin(0.05 * k), "n": k % 201 - 100, "enable": k % 3 != 0, "word": f"w{k}"}


def _parameters(k: int) -> dict:
    """Tunable parameters changed during the run."""
    return {50: {"label": "relabelled ✓"}, 100: {"mode": 1}, 150: {"count": 7, "threshold": 0.9}}.get(k, {})


def _expected(k: int, p: dict) -> dict:
    """The outputs after k steps, computed here from the inputs and parameters."""
    i = _inputs(k)
    above = i["x"] > p["threshold"]
    return {
        "x_floor": math.floor(p["count"] * i["x"]),
        "combined": i["n"] + p["count"] if p["mode"] == 0 else i["n"] * p["count"],
        "half_steps": k // 2,
        "above": above,
        "both": above and i["enable"],
        "gated": float(i["enable"]) * i["x"],
        "echo": p["label"],
        "status": "above" if above else (i["word"] if i["enable"] else "off"),
    }


@pytest.mark.parametrize("fmi", [2, 3])
def test_model_description_declares_each_type(fmus, fmi):
    path = fmus[fmi]
    assert validate_fmu(str(path)) == []
    md = read_model_description(path)
    variables = {v.name: v for v in md.modelVariables}
    assert {name: variables[name].type for name in TYPES[fmi]} == TYPES[fmi]
    [enumeration] = md.typeDefinitions
    assert variables["mode"].declaredType is enumeration
    assert [(i.name, i.value) for i in enumeration.items] == [("sum", "0"), ("product", "1")]
    assert (variables["n"].min, variables["n"].max, variables["count"].max) == ("-100", "100", "10")
    assert (variables["threshold"].min, variables["threshold"].max) == ("0.0", None)
    assert (variables["x_floor"].min, variables["x_floor"].max) == ("-2147483648", "2147483647")
    assert (variables["label"].start, variables["mode"].start, variables["enable"].start) == ("frictwin", "0", "false")
    assert {variables[n].variability for n in ("n", "enable", "word", "x_floor", "above", "echo")} == {"discrete"}
    dependencies = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert dependencies["status"] == {"x", "enable", "word"} and dependencies["echo"] == set()


@pytest.mark.parametrize("fmi", [2, 3])
def test_each_type_through_fmpy_equals_the_stepper_and_the_expectation(fmus, fmi):
    fmu, py = Slave(fmus[fmi], fmi), Stepper(declaration(), "typed")
    fmu.fmu.exitInitializationMode()
    py.initialize()
    params = {"label": "frictwin", "mode": 0, "count": 3, "threshold": 0.5}
    for k in range(STEPS):
        params |= _parameters(k)
        for name, value in {**_parameters(k), **_inputs(k)}.items():
            fmu.set(name, value)
            py.set(name, value)
        observed = {name: fmu.get(name) for name in OUTPUTS}
        assert {n: _bits(v) for n, v in observed.items()} == {n: _bits(py.get(n)) for n in OUTPUTS}, k
        assert observed == _expected(k, params), k
        fmu.fmu.doStep(k * 1e-3, 1e-3)
        py.do_step(k * 1e-3, 1e-3)
    assert fmu.messages == []


@pytest.mark.parametrize("fmi", [2, 3])
def test_wrong_type_and_out_of_range_are_refused_alike(fmus, fmi):
    fmu, py = Slave(fmus[fmi], fmi), Stepper(declaration(), "typed")
    real = "Real" if fmi == 2 else "Float64"
    for name, accessor, kind in [
        ("n", real, "Integer"),
        ("mode", real if fmi == 2 else "Int32", "Enumeration"),
        ("label", real, "String"),
        ("enable", real, "Boolean"),
    ]:
        with pytest.raises(FMICallException):
            fmu.get(name, accessor)
        assert fmu.messages[-1].endswith(
            f"get: variable '{name}' (vr {fmu.vars[name].valueReference}) is of type {kind}"
        )
    for name, value, message in [
        ("n", 101, "set: input 'n' = 101 is outside its range [-100, 100]"),
        ("mode", 2, "set: parameter 'mode' = 2 is outside its range [0, 1]"),
        ("count", -1, "set: parameter 'count' = -1 is outside its range [0, 10]"),
        ("threshold", -0.25, "set: parameter 'threshold' = -0.25 is outside its range [0, inf]"),
    ]:
        with pytest.raises(FMICallException):
            fmu.set(name, value)
        assert fmu.messages[-1].endswith(message)
        with pytest.raises(StepError, match=f"^{message.replace('[', '.').replace(']', '.')}$"):
            py.set(name, value)
    with pytest.raises(FMICallException):
        fmu.set("word", None)  # a NULL string
    assert fmu.messages[-1].endswith("set: no string for 'word'")
    for name, value in [("n", 1.5), ("n", True), ("label", 3), ("enable", "yes"), ("x", "1")]:
        with pytest.raises(StepError, match=f"'{name}' .* is of type"):
            py.set(name, value)
    assert (fmu.get("n"), fmu.get("mode"), fmu.get("label")) == (0, 0, "frictwin")  # nothing was changed


@pytest.mark.parametrize("fmi", [2, 3])
def test_strings_are_part_of_the_fmu_state(fmus, fmi):
    fmu = Slave(fmus[fmi], fmi)
    s = fmu.fmu
    s.exitInitializationMode()
    get, put = (s.getFMUstate, s.setFMUstate) if fmi == 2 else (s.getFMUState, s.setFMUState)
    serialize, deserialize = (
        (s.serializeFMUstate, s.deSerializeFMUstate) if fmi == 2 else (s.serializeFMUState, s.deserializeFMUState)
    )
    fmu.set("label", "Ünïcödé ✓")
    fmu.set("word", "kept")
    state = get()
    blob = serialize(state)
    fmu.set("label", "changed")
    assert fmu.get("echo") == "changed"
    put(state)
    assert (fmu.get("echo"), fmu.get("status")) == ("Ünïcödé ✓", "off")
    fmu.set("label", "changed again")
    put(deserialize(blob))
    assert (fmu.get("echo"), fmu.get("label"), fmu.get("word")) == ("Ünïcödé ✓", "Ünïcödé ✓", "kept")
    with pytest.raises(FMICallException):
        deserialize(bytes(blob[:-1]))
    s.reset()
    assert (fmu.get("echo"), fmu.get("word")) == ("frictwin", "")

    py = Stepper(declaration(), "typed")
    py.initialize()
    py.set("label", "before")
    saved = py.get_state()
    py.set("label", "after")
    py.set_state(saved)
    assert py.get("echo") == "before"


@pytest.mark.parametrize("fmi", [2, 3])
def test_an_integer_output_beyond_32_bits_is_a_divergence(fmus, fmi):
    fmu, py = Slave(fmus[fmi], fmi), Stepper(declaration(), "typed")
    fmu.fmu.exitInitializationMode()
    py.initialize()
    for instance in (fmu, py):
        instance.set("x", 1e9)  # x_floor = 3e9
    with pytest.raises(FMICallException):
        fmu.fmu.doStep(0.0, 1e-3)
    with pytest.raises(StepError) as err:
        py.do_step(0.0, 1e-3)
    message = "doStep: variable 'x_floor' is not a 32-bit integer (3e+09) at t=0.001"
    assert fmu.messages[-1].endswith(message) and str(err.value).endswith(message) and err.value.diverged


def test_declarations_the_types_cannot_hold_are_refused():
    c = Component("Bad", "declarations that must fail")
    x = c.input("x", "", "A real input")
    for declare, match in [
        (lambda: c.parameter("a", 1.5, "", "", type="Integer"), "start must be an integer"),
        (lambda: c.parameter("b", 3, "", "", type="Integer", max=2**31), "exceeds 32 bits"),
        (lambda: c.parameter("c", 0, "m", "", type="Integer"), "has no unit"),
        (lambda: c.parameter("d", 5, "", "", items={"one": "", "two": ""}), "outside"),
        (lambda: c.parameter("e", -1.0, "", "", min=0.0), "outside"),
        (lambda: c.parameter("f", True, "", "", type="Boolean", max=1), "no min or max"),
        (lambda: c.parameter("g", 1, "", "", type="String"), "starts with a str"),
        (lambda: c.output("h", x + 1, "", "", type="Boolean"), "needs a relation"),
        (lambda: c.output("i", [(2, True)], "", "", type="String"), "str literals and String variables"),
    ]:
        with pytest.raises(ValueError, match=match):
            declare()
    label = c.parameter("label", "", "", "", type="String")
    c.output("y", x + label, "", "")
    with pytest.raises(ValueError, match="undeclared or String symbols"):
        c.validate()
