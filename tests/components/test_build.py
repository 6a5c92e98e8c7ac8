"""The builder: a new model needs only its declaration; unchanged models are not rebuilt."""

from __future__ import annotations

import math

import numpy as np
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from components.core.declare import Component
from components.core.fmu_build import build_all, fmu_path


def mass_spring_damper(stiffness: float = 40.0) -> Component:
    c = Component("MassSpringDamper", "m x'' + d x' + k x = F", integrator="dopri5")
    force = c.input("F", "N", "External force")
    m = c.parameter("m", 2.0, "kg", "Mass")
    d = c.parameter("d", 0.8, "kg/s", "Damping")
    k = c.parameter("k", stiffness, "kg/s2", "Stiffness")
    x0 = c.parameter("x_start", 1.0, "m", "Initial position")
    x = c.state("x", x0, "m", "Position", output=True)
    v = c.state("v", 0.0, "m/s", "Velocity", output=True)
    c.der(x, v)
    c.der(v, (force - d * v - k * x) / m)
    return c


def test_new_model_from_its_declaration_alone(tmp_path):
    built = build_all(tmp_path, components=[mass_spring_damper()])
    assert [b.rebuilt for b in built] == [True, True]
    for fmi in (2, 3):
        path = fmu_path(tmp_path, "MassSpringDamper", fmi)
        assert validate_fmu(str(path)) == []
        result = simulate_fmu(str(path), stop_time=3.0, output_interval=1e-3, output=["x"])
        t = result["time"]
        zeta, wn = 0.8 / (2 * math.sqrt(2.0 * 40.0)), math.sqrt(20.0)
        wd = wn * math.sqrt(1 - zeta**2)
        exact = np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
        assert np.max(np.abs(result["x"] - exact)) < 1e-8


def test_build_is_incremental(tmp_path):
    first = build_all(tmp_path, components=[mass_spring_damper()])
    mtimes = [b.path.stat().st_mtime_ns for b in first]
    again = build_all(tmp_path, components=[mass_spring_damper()])
    assert [b.rebuilt for b in again] == [False, False]
    assert [b.path.stat().st_mtime_ns for b in again] == mtimes
    changed = build_all(tmp_path, components=[mass_spring_damper(stiffness=41.0)])
    assert [b.rebuilt for b in changed] == [True, True]


def test_sources_inside_the_fmu_rebuild_with_fmpy_alone(tmp_path):
    """What a user on another platform does: unzip, drop the binary, `fmpy.build`, simulate."""
    import zipfile

    import fmpy.build

    from orchestrator.paths import FMU_DIR

    for fmi in (2, 3):
        unzipped = tmp_path / f"fmi{fmi}"
        with zipfile.ZipFile(FMU_DIR / f"fmi{fmi}" / "Pendulum.fmu") as zf:
            zf.extractall(unzipped)
        for binary in (unzipped / "binaries").rglob("*.so"):
            binary.unlink()
        fmpy.build.build_platform_binary(unzipped)  # its own temporary build folder
        rebuilt = simulate_fmu(
            str(unzipped),
            stop_time=1.0,
            output_interval=1e-3,
            output=["x2"],
            start_values={"x1_start": 1.0, "theta2": 0.0},
        )
        original = simulate_fmu(
            str(FMU_DIR / f"fmi{fmi}" / "Pendulum.fmu"),
            stop_time=1.0,
            output_interval=1e-3,
            output=["x2"],
            start_values={"x1_start": 1.0, "theta2": 0.0},
        )
        assert np.array_equal(rebuilt["x2"], original["x2"]) and np.abs(original["x2"]).max() > 1.0
