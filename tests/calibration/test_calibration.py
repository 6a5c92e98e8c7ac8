"""frictwin calibrate: fits against known truths, flags for poor data, the twin, bad input in one line.

Expectations come from outside the fit: the true parameters of the data's generating scenario,
the encoder's noise (σ² = 1e-10 rad² plus the quantum²/12), a co-simulation of the written twin by
the master, the same data read from a CSV file instead of the log. The 20-seed coverage check is
tests/calibration/test_calibration_coverage.py (slow).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from orchestrator import cli, read_log, run_scenario
from orchestrator.calibration import data, definition, fit, simulator
from orchestrator.calibration.calibrate import calibrate
from orchestrator.paths import SCENARIO_DIR

TRUTH = {"theta1": 5.317, "theta2": 11.6403, "vartheta": 330.0}  # pendulum-sines-data.toml
RIG = {"theta1": 5.317, "theta2": 11.6403, "theta_s": 15.1324}  # StribeckPendulum's defaults
QUANTUM = 2 * math.pi / 1024000
NOISE_RMS = math.sqrt(1e-10 + QUANTUM**2 / 12)


@pytest.fixture(scope="module")
def same_model(tmp_path_factory):
    """The shipped same-model calibration, 20 s of the sum of sines: (calibration.json, fit, out)."""
    out = tmp_path_factory.mktemp("pendulum-sines")
    content, result = calibrate(definition.load("pendulum-sines"), out, show_progress=False)
    return content, result, out


def test_same_model_recovers_the_true_friction(same_model):
    content, result, _ = same_model
    p = content["parameters"]
    assert p["theta1"]["value"] == pytest.approx(TRUTH["theta1"], rel=0.01)
    assert p["theta2"]["value"] == pytest.approx(TRUTH["theta2"], rel=0.01)
    assert p["vartheta"]["value"] == pytest.approx(TRUTH["vartheta"], rel=0.05)
    assert content["rms_residual"]["x1"] == pytest.approx(NOISE_RMS, rel=0.05)  # the encoder's noise, no more
    assert abs(content["residual_autocorrelation"]["x1"]) < 0.05
    assert content["undetermined"] == {} and content["success"]
    assert content["condition"] < content["condition_limit"]
    corr = np.array(content["correlation"]["matrix"])
    assert np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T)
    assert content["simulations"] >= content["nfev"] + content["njev"] * len(result.names) - 1


def test_the_twin_reproduces_the_fitted_simulation(same_model, tmp_path):
    content, result, out = same_model
    twin = out / "pendulum-sines-twin.toml"
    spec = tomllib.loads(twin.read_text())
    assert spec["instances"]["plant"]["parameters"]["theta1"] == content["parameters"]["theta1"]["value"]
    log = tmp_path / "twin.mcap"
    assert run_scenario(twin, log).completed
    replay = read_log(log)
    assert np.array_equal(replay.signal("plant.x1")[1], result.simulated[:, 0])  # bit for bit
    measured = read_log(content["data"]).signal("sensor.y")[1]
    assert np.array_equal(replay.signal("data_sensor.y")[1], measured)  # the data recorded beside it
    assert np.allclose(result.residuals[:, 0], result.simulated[:, 0] - measured, rtol=0, atol=1e-15)
    report = (out / "report.md").read_text()
    assert "![measured and simulated outputs, residuals](fit.png)" in report
    assert (out / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _within_its_uncertainty(shipped: float, fitted: dict) -> bool:
    """A shipped value is the fit's, to 1 % of the fit's standard error: the optimum of an
    ill-conditioned least-squares fit moves in its 6th digit with OpenBLAS's CPU kernels (hydro
    theta1: 4e-6 relative on an AMD EPYC, stderr 3.5 %), far inside what the data determine."""
    return abs(shipped - fitted["value"]) <= 0.01 * fitted["stderr"]


def test_the_shipped_replay_scenarios_hold_the_calibrated_values(same_model, tmp_path):
    content, _, _ = same_model
    fits = {
        "sines": content,
        "hydro": calibrate(definition.load("hydro-rig"), tmp_path / "h", show_progress=False)[0],
    }
    for case, c in fits.items():
        for family in ("ii", "sm"):
            plant = tomllib.loads((SCENARIO_DIR / f"twin-replay-{case}-{family}.toml").read_text())
            values = plant["instances"]["plant"]["parameters"]
            for name, p in c["parameters"].items():
                assert _within_its_uncertainty(values[name], p), (case, name, values[name], p)
            assert values["x1_start"] == pytest.approx(c["initial"]["x1"]["value"], rel=1e-4, abs=1e-9)


def test_a_csv_file_gives_the_same_fit_as_the_log(tmp_path):
    cal = definition.load("pendulum-sines")
    log = read_log(cal.data)
    t, u = log.signal("source.u")
    _, y = log.signal("sensor.y")
    csv = tmp_path / "rig.csv"
    rows = zip((t[:3001] / 1e9).tolist(), u[:3001].tolist(), y[:3001].tolist(), strict=True)
    csv.write_text("t,torque,angle\n" + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in rows))
    results = []
    for source, inputs, outputs in ((cal.data, {"u": "source.u"}, "sensor.y"), (csv, {"u": "torque"}, "angle")):
        this = dataclasses.replace(
            cal,
            data=source,
            window=(0.0, 3.0),
            inputs=inputs,
            outputs=[definition.Output("x1", outputs)],
            initial={"x1": outputs},
            parameters=cal.parameters[:2],
            fixed={"vartheta": 330.0},
        )
        sim = simulator.Simulator(this)
        try:
            results.append(fit.fit(this, data.read(this), sim))
        finally:
            sim.close()
    assert np.array_equal(results[0].values, results[1].values)
    assert results[0].value("theta1") == pytest.approx(TRUTH["theta1"], rel=0.01)


def test_one_instance_reset_per_evaluation_repeats_itself():
    cal = definition.load("pendulum-sines")
    measured = data.read(dataclasses.replace(cal, window=(0.0, 2.0)))
    sim = simulator.Simulator(cal)
    try:
        first = sim.run({**TRUTH, "x1_start": 0.0}, measured.inputs, 0)
        other = sim.run({**TRUTH, "theta1": 9.0, "x1_start": 0.0}, measured.inputs, 0)
        again = sim.run({**TRUTH, "x1_start": 0.0}, measured.inputs, 0)
        assert sim.evaluations == 3
        # the master's runs in one session: the FMU and the inputs' table made once, then reset
        assert (sim.session.loaded, sim.session.reused) == (2, 3 + 2)
    finally:
        sim.close()
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    truth = read_log(cal.data).signal("plant.x1")[1][: len(first)]
    assert np.array_equal(first[:, 0], truth)  # the same trajectory as the co-simulation that made the data


def test_square_wave_that_leaves_the_pendulum_at_rest_is_flagged(tmp_path, capsys):
    cal = definition.load("pendulum-square")
    speed = read_log(cal.data if cal.data.is_file() else _generated(cal)).signal("plant.x2")[1]
    assert np.max(np.abs(speed)) < 0.01  # it never breaks away: creep only
    short = dataclasses.replace(cal, window=(0.0, 10.0))
    content, result = calibrate(short, tmp_path, show_progress=False)
    assert "theta1" in content["undetermined"]
    assert content["parameters"]["theta1"]["relative_stderr"] > 0.2
    report = (tmp_path / "report.md").read_text()
    assert "the data does not determine theta1" in report


def _generated(cal: definition.Calibration) -> Path:
    from orchestrator.studies.prepare import ensure_log

    ensure_log(cal.generate, cal.data)
    return cal.data


def test_the_stribeck_rig_is_fitted_and_its_model_error_reported(tmp_path, capsys):
    assert cli.main(["calibrate", "stribeck-rig-330", "-o", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    content = json.loads((tmp_path / "calibration.json").read_text())
    rms = content["rms_residual"]["x1"]
    assert rms > 100 * NOISE_RMS  # the tanh model cannot follow Stribeck friction: model error, not noise
    assert content["residual_autocorrelation"]["x1"] > 0.9
    assert "are not white" in captured.err and "are not white" in (tmp_path / "report.md").read_text()
    bias = {k: content["parameters"][k]["value"] - RIG[k] for k in ("theta1", "theta2")}
    print(
        f"Stribeck rig, tanh fit at vartheta = 330: RMS residual {rms:.3g} rad; biases against the rig's "
        f"theta1, theta2 (Coulomb): {bias}"
    )
    assert RIG["theta2"] < content["parameters"]["theta2"]["value"] < RIG["theta_s"]  # between Coulomb and static
    rig = tomllib.loads((SCENARIO_DIR / "twin-replay-rig-ii.toml").read_text())["instances"]["plant"]["parameters"]
    for name in ("theta1", "theta2"):
        assert _within_its_uncertainty(rig[name], content["parameters"][name]), name


def _bad_data(tmp_path: Path, rows: list[str], window=(0.0, 0.004), column="y") -> list[str]:
    (tmp_path / "rig.csv").write_text("t,u,y\n" + "\n".join(rows) + "\n")
    (tmp_path / "cal.toml").write_text(f"""
data = "rig.csv"
model = "Pendulum"
inputs = {{ u = "u" }}
outputs = {{ x1 = "{column}" }}
window = [{window[0]}, {window[1]}]
[parameters]
theta1 = {{ start = 5.0, bounds = [0.1, 50.0] }}
""")
    return [str(tmp_path / "cal.toml"), "-o", str(tmp_path / "out")]


GOOD = [f"{k / 1000},{1.0 * k},{0.0}" for k in range(6)]


@pytest.mark.parametrize(
    "rows, window, column, expected",
    [
        (GOOD, (0.0, 0.004), "z", "outputs.x1: {data} has no column 'z' (columns: u, y)"),
        (
            GOOD[:3] + [GOOD[4], GOOD[3]] + GOOD[5:],
            (0.0, 0.004),
            "y",
            "data: {data}: time column 't': line 6: time 0.003 s does not come after the previous 0.004 s",
        ),
        (
            GOOD[:2] + ["0.002,2.0,nan"] + GOOD[3:],
            (0.0, 0.004),
            "y",
            "outputs.x1: {data}: column 'y': line 4: NaN at t = 0.002 s, inside the window [0, 0.004] s",
        ),
        (GOOD, (0.0, 0.5), "y", "window: [0, 0.5] s is outside the data ({data} covers 0 .. 0.005 s"),
        (GOOD, (0.01, 0.02), "y", "window: [0.01, 0.02] s is outside the data"),
    ],
)
def test_bad_data_is_one_line_and_exit_2(tmp_path, capsys, rows, window, column, expected):
    args = _bad_data(tmp_path, rows, window, column)
    assert cli.main(["calibrate", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"frictwin: error: {tmp_path / 'cal.toml'}: ")
    assert expected.format(data=tmp_path / "rig.csv") in err


def test_nan_outside_the_window_is_no_error(tmp_path):
    args = _bad_data(tmp_path, GOOD[:5] + ["0.005,5.0,nan"], (0.0, 0.003))
    cal = definition.load(args[0])
    assert data.read(cal).outputs.shape == (4, 1)


@pytest.mark.parametrize(
    "fixed, expected",
    [
        ("J = 0.0", "instance 'plant' (Pendulum): doStep failed at t=0 s: Pendulum: the integrator failed"),
        ("tau_max = -1.0", "tau_max: -1.0 is outside the range [0, inf] that Pendulum declares for tau_max"),
    ],
)
def test_a_model_failing_at_the_start_values_is_one_line(tmp_path, capsys, fixed, expected):
    args = _bad_data(tmp_path, GOOD)
    cal = tmp_path / "cal.toml"
    cal.write_text(cal.read_text().replace("[parameters]", f"fixed = {{ {fixed} }}\n[parameters]"))
    assert cli.main(["calibrate", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"frictwin: error: {cal}: parameters: the model fails at the start values: ")
    assert expected in err


@pytest.mark.parametrize(
    "text, field",
    [
        ('model = "Pendulum"\ndata = "x.csv"\noutputs = { x1 = "y" }', "parameters"),
        (
            'model = "Pendulum"\ndata = "x.csv"\noutputs = { x1 = "y" }\n[parameters]\ntheta1 = { start = 60.0, '
            "bounds = [0.1, 50.0] }",
            "parameters.theta1.start",
        ),
        ('model = "Pendulum"\nfmu = "a.fmu"\ndata = "x.csv"', "exactly one of 'model'"),
        (
            'model = "Pendulum"\ndata = "x.csv"\noutputs = { x1 = "y" }\nestimate_initial = ["x1"]\n[parameters]\n'
            "theta1 = { start = 5.0 }",
            "estimate_initial",
        ),
        ('modle = "Pendulum"', "unknown field 'modle'"),
    ],
)
def test_bad_calibration_file_is_one_line(tmp_path, capsys, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert cli.main(["calibrate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err and str(path) in err
