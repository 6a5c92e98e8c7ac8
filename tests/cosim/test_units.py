"""Unit checks on every connection: the two ends' units compared by their SI base exponents, a
mismatch refused in one line naming both ends and both units, a factor and offset that convert
between units of one dimension checked against the units' own definitions, ``units = "ignore"``
and ``--no-unit-check`` for the deliberate cases; every shipped scenario still runs.

Independent expectations: the SI definitions (1 deg = pi/180 rad, 1 mm = 1e-3 m, 0 degC = 273.15 K),
the FMUs' own UnitDefinitions, and the values the run hands to the input.
"""

from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from components.core.units import definition, exponents
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run import units
from orchestrator.cosim.run.master import run
from orchestrator.cosim.run.system import System
from orchestrator.errors import UserError
from orchestrator.logs.reader import read_log
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import FMU_DIR, SCENARIO_DIR
from tests.support import shipped

DEG = math.pi / 180
MISMATCH = """name = "mismatch"
stop_time = 0.01
connections = [
    "source.u -> plant.u",
    {connection},
    "source.u -> observer.u",
]
[instances.source]
model = "SignalSource"
[instances.plant]
model = "Pendulum"
[instances.observer]
model = "IIObserverPendulum"
"""


def frictwin(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator", *map(str, args)], capture_output=True, text=True)


def write(tmp_path: Path, connection: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(MISMATCH.format(connection=connection))
    return path


def test_unit_strings_read_as_si_exponents_factor_and_offset():
    assert definition("N.m.s/rad") == ({"kg": 1, "m": 2, "s": -1, "rad": -1}, 1.0, 0.0)
    assert definition("mm") == ({"m": 1}, 1e-3, 0.0)
    assert definition("deg/s") == ({"rad": 1, "s": -1}, DEG, 0.0)
    assert definition("kHz") == ({"s": -1}, 1e3, 0.0)
    assert definition("g") == ({"kg": 1}, 1e-3, 0.0) and definition("kg") == ({"kg": 1}, 1.0, 0.0)
    assert definition("min") == ({"s": 1}, 60.0, 0.0) and definition("ms") == ({"s": 1}, 1e-3, 0.0)
    assert definition("degC") == ({"K": 1}, 1.0, 273.15)
    with pytest.raises(ValueError, match="unknown unit factor 'furlong'"):
        definition("furlong/s")
    with pytest.raises(ValueError, match="not a coherent SI unit"):
        exponents("mm")  # what our FMUs declare stays SI: the builder refuses a scaled unit


def test_the_conversion_between_units_of_one_dimension():
    mm, m = units.resolve("mm", {}), units.resolve("m", {})
    assert units.conversion(mm, m) == (1e-3, 0.0)
    k, d = units.conversion(units.resolve("degC", {}), units.resolve("K", {}))
    assert (k, d) == (1.0, 273.15)
    assert units.problem(("degC", {}), ("K", {}), 1.0, 273.15) == ""
    assert "expected factor = 1.0, offset = 273.15" in units.problem(("degC", {}), ("K", {}))
    assert units.problem(("m", {}), ("", {})) == ""  # an end without a unit is not checked
    assert "no definition" in units.problem(("furlong", {}), ("m", {}))
    assert units.problem(("furlong", {}), ("furlong", {})) == ""  # the same name is the same unit


def test_the_issues_mismatch_is_refused_in_one_line_and_ignore_runs_it(tmp_path):
    bad = frictwin("run", write(tmp_path, '"plant.x2 -> observer.y"'), "-o", tmp_path / "x.mcap")
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1, bad.stderr
    assert "connections[1]: plant.x2 (rad/s) -> observer.y (rad): the units differ" in lines[0]
    assert "(rad/s is s-1.rad, rad is rad)" in lines[0] and 'units = "ignore"' in lines[0]
    assert not (tmp_path / "x.mcap").exists()
    forced = frictwin("run", tmp_path / "s.toml", "-o", tmp_path / "y.mcap", "--no-unit-check")
    assert forced.returncode == 0, forced.stderr
    ignored = write(tmp_path, '{ from = "plant.x2", to = "observer.y", units = "ignore" }', "i.toml")
    proc = frictwin("run", ignored, "-o", tmp_path / "z.mcap")
    assert proc.returncode == 0, proc.stderr
    forced_log, ignored_log = read_log(tmp_path / "y.mcap"), read_log(tmp_path / "z.mcap")
    assert np.array_equal(forced_log.topic("observer")["x2_hat"], ignored_log.topic("observer")["x2_hat"])


def test_the_units_key_takes_check_or_ignore():
    with pytest.raises(UserError, match=r"connections\[0\]\.units: expected one of 'check', 'ignore', got 'off'"):
        sc.from_dict(
            {
                "instances": {"a": {"model": "Pendulum"}, "b": {"model": "Sensor"}},
                "connections": [{"from": "a.x1", "to": "b.x", "units": "off"}],
            }
        )


def relabelled(src: Path, out: Path, variable: str, old: str, new: str, base: str) -> Path:
    """A copy of one of our FMUs whose modelDescription declares ``variable`` in unit ``new``
    (defined by the BaseUnit attributes ``base``): the binary is unchanged."""
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    md = members["modelDescription.xml"].decode()
    head, _, rest = md.partition(f'name="{variable}"')
    rest = rest.replace(f'unit="{old}"', f'unit="{new}"', 1)
    md = head + f'name="{variable}"' + rest
    md = md.replace("<UnitDefinitions>", f'<UnitDefinitions>\n    <Unit name="{new}"><BaseUnit {base}/></Unit>', 1)
    members["modelDescription.xml"] = md.encode()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return out


@pytest.fixture(scope="module")
def degrees(tmp_path_factory) -> Path:
    """Pendulum whose x1 is declared in degrees (the FMU's own definition: factor pi/180 rad)."""
    folder = tmp_path_factory.mktemp("units")
    return relabelled(
        FMU_DIR / "fmi2" / "Pendulum.fmu", folder / "PendulumDeg.fmu", "x1", "rad", "deg", f'rad="1" factor="{DEG!r}"'
    )


def degree_scenario(fmu: Path, **connection) -> sc.Scenario:
    return sc.from_dict(
        {
            "stop_time": 0.5,
            "instances": {
                "source": {"model": "SignalSource"},
                "plant": {"fmu": str(fmu)},
                "observer": {"model": "IIObserverPendulum"},
            },
            "connections": [
                "source.u -> plant.u",
                {"from": "plant.x1", "to": "observer.y", **connection},
                "source.u -> observer.u",
            ],
            "record": {"plant": ["x1"], "observer": ["y"]},
        }
    )


def test_a_factor_converts_degrees_into_radians_and_a_wrong_one_is_refused(degrees, tmp_path):
    with pytest.raises(UserError) as plain:
        System(degree_scenario(degrees)).close()
    message = str(plain.value)
    assert "\n" not in message and "plant.x1 (deg) -> observer.y (rad)" in message
    assert f"factor 1.0 does not convert deg into rad (expected factor = {DEG!r})" in message
    with pytest.raises(UserError, match=r"factor 0\.0175 does not convert deg into rad"):
        System(degree_scenario(degrees, factor=0.0175)).close()
    s = degree_scenario(degrees, factor=0.017453292519943295)
    run(s, [McapRecorder(tmp_path / "deg.mcap")])
    log = read_log(tmp_path / "deg.mcap")
    x1, y = log.topic("plant")["x1"], log.topic("observer")["y"]
    assert np.max(np.abs(x1)) > 0.01 and np.array_equal(y, x1 * DEG)


def test_a_gain_between_equal_units_needs_ignore():
    s = sc.load(SCENARIO_DIR / "t2-tracking-ii.toml")
    c = next(c for c in s.connections if c.target == ("controller", "x2_hat"))
    c.factor = 0.5
    with pytest.raises(UserError, match=r"observer\.x2_hat \(rad/s\) -> controller\.x2_hat \(rad/s\): factor 0\.5 "):
        System(s).close()
    c.units = "ignore"
    System(s).close()


def test_mm_into_metres_on_the_hydraulic_rig(tmp_path):
    fmu = relabelled(
        FMU_DIR / "fmi2" / "HydroMechanical.fmu", tmp_path / "HydroMm.fmu", "x1", "m", "mm", 'm="1" factor="0.001"'
    )
    s = sc.load(SCENARIO_DIR / "hydro-1-ii.toml")
    s.instances["plant"].model, s.instances["plant"].fmu = None, fmu
    into = next(c for c in s.connections if c.source == ("plant", "x1"))
    assert into.target == ("sensor", "x")  # the sensor has no unit: nothing to check
    System(s).close()
    into.target, s.connections = ("observer", "y"), [c for c in s.connections if c.source != ("sensor", "y")]
    with pytest.raises(
        UserError, match=r"plant\.x1 \(mm\) -> observer\.y \(m\): factor 1\.0 .*expected factor = 0\.001"
    ):
        System(s).close()
    into.factor = 1e-3
    System(s).close()


def test_every_shipped_scenario_passes_the_unit_check(tmp_path):
    logs = shipped.measured_logs(tmp_path)
    for name in shipped.NAMES:
        System(shipped.scenario(name, logs)).close()
    assert len(shipped.NAMES) >= 24 and "t2-tracking-ii" in shipped.NAMES and "twin-replay-rig-ii" in shipped.NAMES
