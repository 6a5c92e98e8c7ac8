"""Each FMU, run by fmpy, against the Python implementation of the same declaration.

The generated C and Python perform the same floating-point operations, so the runs agree bit
for bit; the test asserts the issue's 1e-9 relative bound and, separately, exact equality
(which the sliding-mode observers need: a last-bit difference can flip a sign()).
"""

from __future__ import annotations

import math

import pytest

from components import all_components, load
from components.core.stepper import Stepper
from tests.support.harness import Fmu

H = 1e-3
STEPS = 2000  # 2 s


def _plant_run(name: str, u_of_t, **params) -> list[dict]:
    plant = Stepper(load(name), "plant")
    for k, v in params.items():
        plant.set(k, v)
    plant.initialize()
    rows = []
    for k in range(STEPS):
        u = u_of_t(k * H)
        plant.set("u", u)
        rows.append({"y": plant.get("x1"), "u": u})
        plant.do_step(k * H, H)
    return rows


def _pendulum_drive():
    return _plant_run("Pendulum", lambda t: 25 * math.sin(5 * t), vartheta=500.0)


def _hydro_drive():
    return _plant_run("HydroMechanical", lambda t: 15 * math.sin(200 * t))


def _controller_drive():
    return [
        {
            "y": 0.3 * math.sin(7 * t),
            "x2_hat": 2.1 * math.cos(7 * t),
            "theta1_hat": 5 + math.sin(t),
            "theta2_hat": 11 + 0.5 * math.cos(2 * t),
            "xd": 0.3 * math.sin(7 * t + 0.01),
            "xd_dot": 2.1 * math.cos(7 * t),
            "xd_ddot": -14.7 * math.sin(7 * t),
        }
        for t in (k * H for k in range(STEPS))
    ]


CASES = {  # model: (parameters, inputs per step)
    "Pendulum": (dict(vartheta=500.0, tau_max=20.0), lambda: [{"u": 25 * math.sin(5 * k * H)} for k in range(STEPS)]),
    "HydroMechanical": ({}, lambda: [{"u": 15 * math.sin(200 * k * H)} for k in range(STEPS)]),
    "IIObserverPendulum": (dict(vartheta=500.0, k1=0.7, gamma1=0.7), _pendulum_drive),
    "SMObserverPendulum": (dict(vartheta=500.0, alpha1=200.0, alpha2=2000.0, gamma0=1000.0), _pendulum_drive),
    "IIObserverHydro": ({}, _hydro_drive),
    "SMObserverHydro": (dict(c4=1.1), _hydro_drive),
    "AdaptiveTrackingController": ({}, _controller_drive),
    "Reference": ({}, lambda: [{}] * STEPS),
    "SignalSource": (dict(kind=1, A=14.0, omega=math.pi / 3), lambda: [{}] * STEPS),
    "Sensor": (
        dict(noise_variance=1e-4, seed=11, quantum=2 * math.pi / 1024000),
        lambda: [{"x": math.sin(3 * k * H)} for k in range(STEPS)],
    ),
    "MultiSine": (dict(offset=0.5), lambda: [{}] * STEPS),
    "StribeckPendulum": (dict(tau_max=20.0), lambda: [{"u": 25 * math.sin(5 * k * H)} for k in range(STEPS)]),
}


def test_every_model_is_covered():
    assert set(CASES) == set(all_components())


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", list(CASES))
def test_fmu_matches_python_implementation(name, fmi):
    params, drive = CASES[name]
    inputs = drive()
    component = load(name)
    observed = [v.name for v in component.variables if v.causality in ("output", "local")]
    fmu = Fmu(name, fmi, **params).start()
    py = Stepper(component, name)
    for k, v in params.items():
        py.set(k, v)
    py.initialize()
    worst, exact = 0.0, True
    for k, values in enumerate(inputs):
        for key, value in values.items():
            fmu.set(key, value)
            py.set(key, value)
        a = fmu.get_many(observed)
        b = [py.get(n) for n in observed]
        exact &= a == b
        worst = max([worst] + [abs(x - y) / max(abs(y), 1e-300) for x, y in zip(a, b, strict=True) if x != y])
        fmu.do_step(k * H, H)
        py.do_step(k * H, H)
    assert worst <= 1e-9
    assert exact, f"largest relative difference {worst:.3g}"
