"""Values and calls an importer must not make (issue 10, finding 12), refused alike by every
shipped FMU and by the Python stepper, with a message naming the variable, value and range."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException

from components import all_components, stepper
from components.core.stepper import StepError
from tests.support.harness import Fmu, fmu_file

MODELS = list(all_components())
H = 1e-3

OUT_OF_RANGE = [  # model, parameter, value, the range in the message
    ("Sensor", "noise_variance", -1e-4, "[0, inf]"),
    ("Sensor", "quantum", -1e-3, "[0, inf]"),
    ("Reference", "form", 7, "[0, 2]"),
    ("Reference", "form", -1, "[0, 2]"),
    ("Reference", "b", -2.0, "[0, inf]"),
    ("SignalSource", "kind", 3, "[0, 2]"),
    ("Pendulum", "tau_max", -200.0, "[0, inf]"),
    ("SMObserverHydro", "L", -650.0, "[0, inf]"),
]


def _message(py, exc: StepError) -> str:
    """The stepper's message without its instance name, as the FMU logs it."""
    return str(exc).removeprefix(f"{py.name}: ")


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize(("model", "name", "value", "bounds"), OUT_OF_RANGE)
def test_a_value_outside_the_declared_range_is_refused(model, name, value, bounds, fmi):
    message = f"set: parameter '{name}' = {value:.15g} is outside its range {bounds}"
    f = Fmu(model, fmi)
    start = f.get(name)
    for step_mode in (False, True):  # when it is set, not later, and in every mode it may be set in
        with pytest.raises(FMICallException):
            f.set(name, value)
        assert f.messages[-1].endswith(message), f.messages
        assert f.get(name) == start
        if not step_mode:
            f.start()
    f.do_step(0.0, H)  # a refused value changes nothing
    py = stepper(model)
    with pytest.raises(StepError) as err:
        py.set(name, value)
    assert _message(py, err.value) == message


@pytest.mark.parametrize("fmi", [2, 3])
def test_ranges_and_enumerations_are_in_the_model_description(fmi):
    sensor = {v.name: v for v in read_model_description(fmu_file("Sensor", fmi)).modelVariables}
    assert (sensor["noise_variance"].min, sensor["quantum"].min, sensor["noise_variance"].max) == ("0.0", "0.0", None)
    assert (sensor["seed"].type, sensor["seed"].min, sensor["seed"].max) == (
        "Integer" if fmi == 2 else "Int32",
        "-2147483648",
        "2147483647",
    )
    for model, name, items in [
        ("Reference", "form", ["smooth", "printed", "rich"]),
        ("SignalSource", "kind", ["sine", "square", "constant"]),
    ]:
        md = read_model_description(fmu_file(model, fmi))
        variable = next(v for v in md.modelVariables if v.name == name)
        assert (variable.type, variable.start, variable.min, variable.max) == ("Enumeration", "0", "0", "2")
        assert [(i.name, int(i.value)) for i in variable.declaredType.items] == [(n, k) for k, n in enumerate(items)]
        assert all(i.description for i in variable.declaredType.items)


@pytest.mark.parametrize("fmi", [2, 3])
def test_an_enumeration_takes_its_own_fmi_call(fmi):
    """fmpy sets an Enumeration with fmi2SetInteger / fmi3SetInt64; form 2 is A sin(wt)."""
    result = simulate_fmu(
        str(fmu_file("Reference", fmi)), stop_time=1.0, output_interval=1e-3, start_values={"form": 2}, output=["xd"]
    )
    assert np.abs(result["xd"] - 0.3 * np.sin(7.0 * result["time"])).max() < 1e-15
    f = Fmu("Reference", fmi, form=2)
    assert f.get("form") == 2
    if fmi == 3:
        with pytest.raises(FMICallException):
            f.slave.setInt32([f.vars["form"].valueReference], [1])
        assert f.messages[-1].endswith("set: variable 'form' (vr 1) is of type Enumeration")


def test_integers_beyond_32_bits_are_refused_by_the_stepper_and_wrap_in_an_importers_ctypes():
    py = stepper("Sensor")
    with pytest.raises(StepError) as err:
        py.set("seed", 2**32 + 1)
    assert _message(py, err.value) == (
        "set: parameter 'seed' = 4294967297 is outside its range [-2147483648, 2147483647]"
    )
    py.set("seed", 2**31 - 1)
    assert py.get("seed") == 2**31 - 1
    # The FMU's C API takes 32 bits, so the FMU never sees 2**32 + 1: an importer converting with
    # ctypes (as fmpy does) passes 1. Importers must check the declared min/max themselves.
    assert (ctypes.c_int * 1)(2**32 + 1)[0] == 1


BAD_STEPS = [math.inf, math.nan, 0.0, -H]


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", MODELS)
def test_do_step_refuses_a_non_finite_or_non_positive_step(model, fmi):
    for t, h in [(0.0, h) for h in BAD_STEPS] + [(math.inf, H), (math.nan, H)]:
        f = Fmu(model, fmi).start()  # a refused step leaves the instance in error mode: a new one each time
        with pytest.raises(FMICallException):
            f.do_step(t, h)
        message = f"{model}: doStep needs a finite time and a positive, finite step (t={t:.9g}, h={h:.9g})"
        assert f.messages[-1].endswith(message), f.messages
        py = stepper(model)
        py.initialize()
        with pytest.raises(StepError) as err:
            py.do_step(t, h)
        assert _message(py, err.value) == message


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", MODELS)
def test_do_step_refuses_stepping_back_or_skipping_ahead(model, fmi):
    for steps, t in [(2, H), (2, 0.0), (1, 3 * H)]:  # back one step, back to the start, ahead two steps
        f, py = Fmu(model, fmi).start(), stepper(model)
        py.initialize()
        for k in range(steps):
            f.do_step(k * H, H)
            py.do_step(k * H, H)
        now = steps * H
        message = (
            f"{model}: doStep from t={t:.17g}, but the time is {now:.17g} (the end of the last step): "
            "stepping back or skipping ahead is refused"
        )
        with pytest.raises(FMICallException):
            f.do_step(t, H)
        assert f.messages[-1].endswith(message), f.messages
        with pytest.raises(StepError) as err:
            py.do_step(t, H)
        assert _message(py, err.value) == message


def _restarted(f: Fmu, start_time: float) -> Fmu:
    f.slave.reset()
    if f.fmi == 2:
        f.slave.setupExperiment(startTime=start_time)
        f.slave.enterInitializationMode()
    else:
        f.slave.enterInitializationMode(startTime=start_time)
    return f.start()


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_communication_point_may_differ_from_the_time_by_rounding_only(fmi):
    """t must equal the end of the last step within 1e-9 relative (absolute below 1 s) and
    within half the step: a master's t = k*h, or integer nanoseconds / 1e9, is never refused."""
    f, py = Fmu("Sensor", fmi).start(), stepper("Sensor")
    py.initialize()
    for k in range(3000):  # as the orchestrator computes it, from integer nanoseconds
        f.do_step(k * 1_000_000 / 1e9, H)
        py.do_step(k * 1_000_000 / 1e9, H)
    end = 2999 * 1_000_000 / 1e9 + H  # the end of the last step
    late = end * (1 + 0.9e-9)  # within 1e-9 relative
    for instance in (f, py):
        instance.do_step(late, H)
    end = late + H
    with pytest.raises(FMICallException):
        f.do_step(end * (1 + 1.1e-9), H)
    with pytest.raises(StepError):
        py.do_step(end * (1 + 1.1e-9), H)
    # at 1e7 s, 1e-9 relative would be 10 ms: the half-step bound refuses skipping a 1 ms step
    f, py = _restarted(Fmu("Sensor", fmi), 1e7), stepper("Sensor")
    py.initialize(start_time=1e7)
    for instance in (f, py):
        instance.do_step(1e7 + 0.4 * H, H)
    with pytest.raises(FMICallException):
        f.do_step(1e7 + 3.4 * H, H)
    with pytest.raises(StepError, match="stepping back or skipping ahead is refused"):
        py.do_step(1e7 + 3.4 * H, H)
