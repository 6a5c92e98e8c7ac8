"""Every FMU as an importer sees it: validation, model description, binaries, FMI semantics."""

from __future__ import annotations

import math
import subprocess
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from components import all_components
from tests.support.harness import Fmu, fmu_file

MODELS = list(all_components())
H = 1e-3


def test_every_interface_model_is_declared():
    assert set(MODELS) == {
        "Pendulum",
        "HydroMechanical",
        "IIObserverPendulum",
        "SMObserverPendulum",
        "IIObserverHydro",
        "SMObserverHydro",
        "AdaptiveTrackingController",
        "Reference",
        "SignalSource",
        "Sensor",
        "MultiSine",
        "StribeckPendulum",
    }


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", MODELS)
def test_fmu_validates_and_describes_itself(name, fmi):
    path = fmu_file(name, fmi)
    assert validate_fmu(str(path)) == []
    md = read_model_description(path)
    assert md.fmiVersion == ("2.0" if fmi == 2 else "3.0")
    assert float(md.defaultExperiment.stepSize) == 1e-3
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    for v in md.modelVariables:
        assert v.description, f"{v.name} has no description"
    component = all_components()[name]
    declared = {v.name: v for v in component.variables}
    names = [v.name for v in md.modelVariables]
    assert names[: len(declared)] == list(declared)
    states = [v.name for v in component.continuous_states]
    if component.integrator == "dopri5":  # Model Exchange: der(x), then event indicators
        assert md.modelExchange is not None and md.modelExchange.modelIdentifier == name
        assert names[len(declared) : len(declared) + len(states)] == [f"der({s})" for s in states]
        assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in states]
        assert [d.variable.derivative.name for d in md.derivatives] == states
    else:
        assert md.modelExchange is None and names == list(declared)
    for v in md.modelVariables[: len(declared)]:
        d = declared[v.name]
        assert (v.unit or "") == d.unit
        assert v.type == (d.type.value if fmi == 2 else d.type.fmi3)
        assert [None if x is None else float(x) for x in (v.min, v.max)] == [d.min, d.max]
        if v.causality == "parameter":
            assert float(v.start) == d.start
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    assert {"sources/model.c", "sources/fw_runtime.c", "sources/fw_runtime.h"} <= names
    assert (f"sources/fw_fmi{fmi}.c") in names
    if fmi == 3:
        assert "sources/buildDescription.xml" in names


@pytest.mark.parametrize("fmi", [2, 3])
def test_binaries_link_no_python(fmi, tmp_path):
    for name in MODELS:
        with zipfile.ZipFile(fmu_file(name, fmi)) as zf:
            binary = next(n for n in zf.namelist() if n.endswith(".so"))
            zf.extract(binary, tmp_path)
        dynamic = subprocess.run(
            ["readelf", "-d", str(tmp_path / binary)], capture_output=True, text=True, check=True
        ).stdout
        needed = [line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line]
        assert needed and not any("python" in lib for lib in needed), needed


def _dependencies(name: str, fmi: int) -> dict[str, set[str]]:
    md = read_model_description(fmu_file(name, fmi))
    return {o.variable.name: {d.name for d in o.dependencies} for o in md.outputs}


@pytest.mark.parametrize("fmi", [2, 3])
def test_model_structure_declares_real_feedthrough(fmi):
    assert _dependencies("Pendulum", fmi) == {"x1": set(), "x2": set(), "u_applied": {"u"}}
    assert _dependencies("IIObserverPendulum", fmi) == {"x2_hat": {"y"}, "theta1_hat": {"y"}, "theta2_hat": {"y"}}
    assert all(d == set() for d in _dependencies("SMObserverPendulum", fmi).values())
    assert _dependencies("IIObserverHydro", fmi)["x3_hat"] == set()
    assert _dependencies("AdaptiveTrackingController", fmi)["u"] == {
        "y",
        "x2_hat",
        "theta1_hat",
        "theta2_hat",
        "xd",
        "xd_dot",
        "xd_ddot",
    }
    assert _dependencies("Sensor", fmi) == {"y": {"x"}}
    assert _dependencies("Reference", fmi) == {"xd": set(), "xd_dot": set(), "xd_ddot": set()}


def _drive(f: Fmu, steps: int, start: int = 0, phase: float = 0.0) -> list[list[float]]:
    rows = []
    for k in range(start, start + steps):
        f.set("u", 20 * math.sin(5 * k * H + phase))
        f.do_step(k * H, H)
        rows.append(f.get_many(["x1", "x2", "u_applied"]))
    return rows


@pytest.mark.parametrize("fmi", [2, 3])
def test_twenty_instances_are_independent(fmi):
    solo = [_drive(Fmu("Pendulum", fmi, f"solo{i}", vartheta=500.0).start(), 300, phase=i) for i in range(20)]
    many = [Fmu("Pendulum", fmi, f"p{i}", vartheta=500.0).start() for i in range(20)]
    together = [[] for _ in many]
    for k in range(300):
        for i, f in enumerate(many):  # interleaved
            together[i] += _drive_one(f, k, i)
    assert together == solo
    assert len({tuple(r[-1]) for r in solo}) == 20


def _drive_one(f: Fmu, k: int, phase: float) -> list[list[float]]:
    f.set("u", 20 * math.sin(5 * k * H + phase))
    f.do_step(k * H, H)
    return [f.get_many(["x1", "x2", "u_applied"])]


STATEFUL = {  # model: (parameters, driven inputs, outputs compared)
    "Pendulum": (dict(vartheta=500.0), ["u"], ["x1", "x2"]),
    "IIObserverPendulum": (dict(vartheta=50.0), ["y", "u"], ["x2_hat", "theta1_hat", "theta2_hat"]),
    "SMObserverPendulum": (dict(gamma0=1000.0), ["y", "u"], ["x2_hat", "theta1_hat", "theta2_hat"]),
    "Sensor": (dict(noise_variance=1e-4, seed=7, quantum=1e-3), ["x"], ["y"]),
}


def _run(f: Fmu, inputs: list[str], outputs: list[str], k0: int, k1: int) -> list[list[float]]:
    rows = []
    for k in range(k0, k1):
        for j, name in enumerate(inputs):
            f.set(name, (0.5 if name in ("y", "x") else 20.0) * math.sin((3 + j) * k * H))
        f.do_step(k * H, H)
        rows.append(f.get_many(outputs))
    return rows


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", list(STATEFUL))
def test_state_restore_and_reset_reproduce_bit_for_bit(name, fmi):
    params, inputs, outputs = STATEFUL[name]
    f = Fmu(name, fmi, **params).start()
    first = _run(f, inputs, outputs, 0, 500)
    s = f.slave
    state = s.getFMUstate() if fmi == 2 else s.getFMUState()
    blob = s.serializeFMUstate(state) if fmi == 2 else s.serializeFMUState(state)
    second = _run(f, inputs, outputs, 500, 1000)
    s.setFMUstate(state) if fmi == 2 else s.setFMUState(state)
    assert _run(f, inputs, outputs, 500, 1000) == second
    restored = s.deSerializeFMUstate(blob) if fmi == 2 else s.deserializeFMUState(blob)
    s.setFMUstate(restored) if fmi == 2 else s.setFMUState(restored)
    assert _run(f, inputs, outputs, 500, 1000) == second
    s.reset()
    if fmi == 2:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
    else:
        s.enterInitializationMode(startTime=0.0)
    for key, value in params.items():
        f.set(key, value)
    f.start()
    assert _run(f, inputs, outputs, 0, 1000) == first + second


@pytest.mark.parametrize("fmi", [2, 3])
def test_non_finite_input_is_an_error_not_garbage(fmi):
    f = Fmu("Pendulum", fmi).start()
    f.do_step(0.0, H)
    x = f.get_many(["x1", "x2"])
    f.set("u", float("nan"))
    with pytest.raises(FMICallException) as err:
        f.do_step(H, H)
    assert err.value.status == 3  # error
    assert any("input 'u' is not finite" in m for m in f.messages), f.messages
    assert f.get_many(["x1", "x2"]) == x


@pytest.mark.parametrize("fmi", [2, 3])
def test_divergence_inside_a_step_is_reported(fmi):
    f = Fmu("SMObserverPendulum", fmi, theta1_bar=-1e6, x2_hat_start=1.0).start()
    last = None
    with pytest.raises(FMICallException):
        for k in range(200):
            f.do_step(k * H, H)
            last = f.get("x2_hat")
    assert any("became non-finite in the step from t=" in m for m in f.messages), f.messages
    assert math.isfinite(last) and f.get("x2_hat") == last  # the failed step was not committed


@pytest.mark.parametrize("fmi", [2, 3])
def test_misuse_is_rejected_with_a_message(fmi):
    f = Fmu("IIObserverPendulum", fmi).start()
    with pytest.raises(FMICallException):
        f.set("x2_hat", 1.0)
    with pytest.raises(FMICallException):
        f.set("k1", 2.0)  # enters the initial values: fixed after initialisation
    f.set("m", 22.0)  # tunable
    assert any("'x2_hat' (vr" in m and "not a parameter or input" in m for m in f.messages)
    assert any("'k1'" in m and "fixed parameter" in m for m in f.messages)


def test_wrong_instantiation_token_is_refused():
    f = Fmu("Pendulum", 2)
    f.slave.freeInstance()
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    slave = FMU2Slave(
        guid="{00000000-0000-0000-0000-000000000000}",
        unzipDirectory=extract(fmu_file("Pendulum", 2)),
        modelIdentifier="Pendulum",
    )
    with pytest.raises(Exception, match="instantiate"):
        slave.instantiate()
