"""The FMI standard's Reference FMUs through ``frictwin run`` (co-simulation, 1 ms), against
fmpy's ``simulate_fmu`` at the same step and the FMUs' own results (``<Model>_out.csv``).

Expectations and tolerances:

* fmpy: every recorded output equal to 1e-12 of its range (max |a - b| / max |b|). Roberts is
  the exception, explained and checked in its own test.
* ``<Model>_out.csv``: these are the FMUs' own co-simulation results at a coarser output
  interval. Each Reference FMU integrates with a fixed internal step (Dahlquist 0.1 s,
  VanDerPol 10 ms, Stair 0.2 s, BouncingBall and StateSpace 1 ms ...) that does not depend on
  the communication step as long as that is no coarser, so our 1 ms points sample the same
  internal trajectory and the CSV's times (on our grid; the right limit at an event) must be
  reproduced to the last digits: 1e-12 of the range. Roberts' CSV is a copy of BouncingBall's
  (columns h, v), so it has nothing to compare.

The logs are read with the mcap library and json alone (``benchmarks.reference_fmus``).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_fmus import (
    REFERENCE_DIR,
    STOP_TIMES,
    against_csv,
    against_fmpy,
    clocks_scenario,
    fmpy_run,
    fmu_path,
    frictwin_run,
    reference_csv,
    scenario,
)
from orchestrator.cosim.status import FmiStatus

pytestmark = pytest.mark.skipif(
    not REFERENCE_DIR.exists(), reason=f"the Reference FMUs are not at {REFERENCE_DIR} (../shared/reference-fmus)"
)

RTOL = 1e-12
CS_MODELS = [(m, 2) for m in ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol")] + [
    (m, 3) for m in ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "StateSpace", "VanDerPol")
]


@pytest.mark.parametrize(("model", "fmi"), CS_MODELS, ids=[f"{m}-fmi{v}" for m, v in CS_MODELS])
def test_co_simulation_equals_fmpy_and_the_reference_results(model, fmi, tmp_path):
    path, stop = fmu_path(model, fmi), STOP_TIMES[model]
    run = frictwin_run(scenario(path, stop), tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.status == ("terminated" if model == "Stair" else "completed")
    recorded = set(run.schemas["/m"]["properties"]) - {"t"}
    outputs = {
        v.name for v in __import__("fmpy").read_model_description(str(path)).modelVariables if v.causality == "output"
    }
    assert recorded == outputs  # every output, of every type
    theirs = fmpy_run(path, stop)
    diffs = against_fmpy(run, theirs)
    assert set(diffs) == set(theirs.dtype.names) - {"time"}  # every output fmpy records is compared
    assert max(diffs.values()) <= RTOL, diffs
    csv = against_csv(run, model)
    assert csv and max(csv.values()) <= RTOL, csv
    times, _ = reference_csv(model)
    assert len(times) > 10 or model == "Resource"  # the comparison covers the CSV's rows


def _roberts_by_hand(path: Path, stop: float, points) -> np.ndarray:
    """Roberts driven with fmpy's FMU3Slave through the given communication points: (y1, y2, y3) rows."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier="Roberts", instanceName="r")
    fmu.instantiate()
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    vrs = [v.valueReference for v in md.modelVariables if v.name in ("y1", "y2", "y3")]
    rows = [fmu.getFloat64(vrs)]
    for t, h in points:
        fmu.doStep(t, h)
        rows.append(fmu.getFloat64(vrs))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(rows)


def test_roberts_differs_from_fmpy_only_by_the_last_bits_of_the_communication_points(tmp_path):
    """Roberts steps at 1e-6 s inside doStep and treats times within 1e-5 s as equal, so whether it
    takes one more internal step depends on the last bit of the communication point: ours are
    k * 1e6 ns / 1e9 (exactly rounded) with h = 1e-3, fmpy's (n + 1) * 0.001 in floating point with
    h their difference. Driven by hand (fmpy's FMU3Slave) through our points it equals our run bit
    for bit, through fmpy's points it equals simulate_fmu bit for bit; the two differ by up to
    1.2e-6 of y3's range. Its reference CSV is BouncingBall's (h, v): nothing to compare."""
    path, stop, n = fmu_path("Roberts", 3), 1.0, 1000
    run = frictwin_run(scenario(path, stop), tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    ours = np.array([run.values(name) for name in ("y1", "y2", "y3")]).T
    assert np.array_equal(ours, _roberts_by_hand(path, stop, [(k * 1_000_000 / 1e9, 1e-3) for k in range(n)]))
    theirs = fmpy_run(path, stop)
    fmpy_points = [(k * 1e-3, (k + 1) * 1e-3 - k * 1e-3) for k in range(n)]
    assert np.array_equal(
        np.array([theirs[c] for c in ("y1", "y2", "y3")]).T, _roberts_by_hand(path, stop, fmpy_points)
    )
    assert 0 < max(against_fmpy(run, theirs).values()) < 1e-5
    _, columns = reference_csv("Roberts")
    assert set(columns) == {"h", "v"} and not against_csv(run, "Roberts")


@pytest.mark.parametrize("fmi", [2, 3])
def test_stair_ends_terminated_where_it_asks(fmi, tmp_path):
    """Stair counts the seconds and asks to stop when the counter reaches 10, at t = 9 s (fmi2Discard
    with fmi2Terminated, or terminateSimulation): the run ends there with every sample, exit 0."""
    path = fmu_path("Stair", fmi)
    run = frictwin_run(scenario(path, 12.0), tmp_path)
    assert run.returncode == 0, run.stderr
    assert "instance 'm' (Stair) asked to stop at t=9 s" in run.stdout
    result = run.metadata["frictwin.result"]
    assert (result["status"], result["samples"], result["end_time"]) == ("terminated", "9001", "9.0")
    assert "asked to stop at t=9 s" in result["message"]
    counter = run.values("counter")
    assert len(counter) == 9001 and counter[-1] == 10 and counter[-2] == 9
    theirs = fmpy_run(path, 12.0)
    assert len(theirs) == 9001 and np.array_equal(theirs["counter"], counter)


@pytest.mark.parametrize("status", [FmiStatus.ERROR, FmiStatus.DISCARD])
def test_an_fmu_error_is_still_an_error(status, monkeypatch):
    """A doStep that fails (an error, or a discard without fmi2Terminated) from t = 1 s ends the run
    as an error (exit code 1) with the samples up to 1 s, not as a termination."""
    from orchestrator import run_scenario
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.slaves.fmi2 import Fmi2Slave

    original = Fmi2Slave.stepper

    def stepper(self, t, h):
        f, args = original(self, t, h)
        return (lambda *a: status if t.value >= 1.0 else f(*a)), args

    monkeypatch.setattr(Fmi2Slave, "stepper", stepper)
    s = sc.from_dict({"stop_time": 2.0, "instances": {"d": {"fmu": str(fmu_path("Dahlquist", 2))}}})
    result = run_scenario(s)
    assert (result.status, result.status.exit_code, result.samples) == ("error", 1, 1001)
    assert "instance 'd' (Dahlquist): doStep failed at t=1 s" in result.message


def test_clocks_runs_scheduled_once_its_triggered_clock_is_driven(tmp_path):
    """Clocks (Scheduled Execution only) alone is refused in one line: its triggered input clock
    has no driver; driven by a table it runs (its results: tests/cosim/test_clocks.py)."""
    run = frictwin_run(scenario(fmu_path("Clocks", 3), 1.0), tmp_path)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1 and "Traceback" not in run.stderr
    assert "input clock 'inClock2' (input clock, intervalVariability=\"triggered\") has no driver" in lines[0], lines[0]
    run = frictwin_run(
        clocks_scenario(fmu_path("Clocks", 3), STOP_TIMES["Clocks"], tmp_path / "driven"), tmp_path / "driven"
    )
    assert run.returncode == 0 and run.status == "completed", run.stderr
    assert run.values("inClock1Ticks")[-1] == 11 and run.values("totalInClockTicks")[-1] == 16


# -- StateSpace: arrays and structural parameters --------------------------------------------

A = [[-1.0, 0.0, 0.0], [1.0, -2.0, 0.0], [0.0, 1.0, -3.0]]
SISO = {
    "m": 1,
    "n": 3,
    "r": 1,
    "A": A,
    "B": [[1.0], [0.0], [0.0]],
    "C": [[0.0, 0.0, 1.0]],
    "D": [[0.5]],
    "x0": [0.0, 0.0, 0.0],
    "u": [2.0],
}


@pytest.fixture(scope="module")
def state_space_fixed(tmp_path_factory) -> Path:
    """StateSpace rebuilt from its own sources with the upstream fix of its ``setUInt64`` (this
    build reads the value before checking nValues, so every structural parameter is refused:
    "Expected nValues >= 2 but was 1") and of its build description's model identifier."""
    if shutil.which("cmake") is None:
        pytest.skip("cmake is needed to rebuild StateSpace from its sources")
    from fmpy.build import build_platform_binary

    root = tmp_path_factory.mktemp("statespace")
    unzipped = root / "unzipped"
    with zipfile.ZipFile(fmu_path("StateSpace", 3)) as zf:
        zf.extractall(unzipped)
    model = unzipped / "sources" / "model.c"
    text = model.read_text()
    read = "    const uint64_t v = values[(*index)++];\n"
    assert text.count(read) == 1
    text = text.replace(read, "    ASSERT_NVALUES(1);\n" + read).replace(
        "            ASSERT_NVALUES(1);\n            M(", "            M("
    )
    model.write_text(text)
    build = unzipped / "sources" / "buildDescription.xml"
    build.write_text(build.read_text().replace('modelIdentifier="LinearTransform"', 'modelIdentifier="StateSpace"'))
    shutil.rmtree(unzipped / "binaries")
    try:
        build_platform_binary(unzipped, cmake_options={"CMAKE_C_FLAGS:STRING": "-DFMI3_FUNCTION_PREFIX="})
    except (subprocess.CalledProcessError, OSError) as exc:
        pytest.skip(f"StateSpace could not be rebuilt: {exc}")
    out = root / "StateSpace.fmu"
    with zipfile.ZipFile(out, "w") as zf:
        for f in sorted(unzipped.rglob("*")):
            zf.write(f, f.relative_to(unzipped).as_posix())
    return out


def test_state_space_sets_structural_parameters_in_configuration_mode(tmp_path):
    """The shipped build refuses any structural parameter; that the FMU's own setter says so
    (rather than "can only be set in Configuration Mode") shows they are set in configuration mode."""
    run = frictwin_run(scenario(fmu_path("StateSpace", 3), 1.0, parameters={"m": 1}), tmp_path)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr
    assert "StateSpace refused the structural parameters m: Expected nValues >= 2 but was 1" in lines[0]


def euler(stop: float, h: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """The FMU's own scheme, independently: forward Euler at its fixed 1 ms step; (x, y) rows."""
    a, b, c, d = (np.array(SISO[k]) for k in "ABCD")
    u, x = np.array(SISO["u"]), np.zeros(3)
    xs, ys = [x.copy()], [c @ x + d @ u]
    for _ in range(round(stop / h)):
        x = x + h * (a @ x + b @ u)
        xs.append(x.copy())
        ys.append(c @ x + d @ u)
    return np.array(xs), np.array(ys)


def test_state_space_runs_a_three_state_siso_system_set_from_the_scenario(state_space_fixed, tmp_path):
    """m = r = 1 (one input, one output), n = 3 states, A, B, C, D from the scenario as nested TOML
    arrays: the log has x as a list of 3 and y of 1, equal to the Euler recursion of the FMU's
    scheme to 1e-12 and within the scheme's O(h) error of the exact solution (matrix exponential)."""
    from scipy.linalg import expm

    stop = 2.0
    run = frictwin_run(scenario(state_space_fixed, stop, parameters=SISO, record=["x", "y", "A"]), tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    props = run.schemas["/m"]["properties"]
    assert props["x"]["x-shape"] == [3] and props["y"]["x-shape"] == [1] and props["A"]["x-shape"] == [3, 3]
    assert props["x"]["items"] == {"type": "number"} and props["A"]["minItems"] == props["A"]["maxItems"] == 9
    x, y = np.array(run.values("x")), np.array(run.values("y"))
    assert run.values("A")[-1] == [v for row in A for v in row]  # flat, row-major
    xe, ye = euler(stop)
    assert np.max(np.abs(x - xe)) <= RTOL * np.max(np.abs(xe))
    assert np.max(np.abs(y - ye)) <= RTOL * np.max(np.abs(ye))
    a, b, u = np.array(A), np.array(SISO["B"]), np.array(SISO["u"])
    exact = np.array([np.linalg.solve(a, (expm(a * t) - np.eye(3)) @ b @ u) for t in np.arange(len(x)) * 1e-3])
    assert np.max(np.abs(x - exact)) < 2e-3 * np.max(np.abs(exact))  # Euler, h = 1 ms, rates up to 3/s


def test_a_non_finite_array_element_is_named(state_space_fixed, tmp_path):
    unstable = {**SISO, "A": [[800.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], "C": [[1.0, 0.0, 0.0]]}
    run = frictwin_run(scenario(state_space_fixed, 2.0, parameters=unstable, record=["x", "y"]), tmp_path)
    assert run.returncode == 1 and run.status == "diverged", run.stderr
    message = run.metadata["frictwin.result"]["message"]
    assert "instance 'm' variable 'x[1]' is not finite" in message or "variable 'y[1]' is not finite" in message
    assert all(math.isfinite(v) for m in run.messages["/m"] for v in m["x"])
