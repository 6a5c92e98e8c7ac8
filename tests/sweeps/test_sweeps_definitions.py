"""Sweep files and the runs they expand to, without a cluster: every mistake in a sweep file is
one line naming the file, the arm and the field (exit code 2); grids, samples, seeds and run ids
are checked against independent expectations (numpy's spacings, the Latin hypercube's strata,
the normal distribution's moments)."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from orchestrator import cli
from orchestrator.paths import ROOT, SCENARIO_DIR
from orchestrator.sweeps import definitions, points, probe, sampling


def load(spec):
    """A sweep as ``frictwin sweep`` reads it: the file, then checked against its models."""
    sweep = definitions.load(spec)
    probe.check(sweep)
    return sweep


BASE = """name = "s"
stop_time = 1.0
window = [0.5, inf]
seeds = 2

[arms.ii]
scenario = "t1-sine-ii"
[arms.sm]
scenario = "t1-sine-sm-good-prior"
set = { "observer.alpha1" = 12.0 }

[grid]
"sensor.noise_variance" = { log = [1e-8, 1e-6], n = 3 }
"""


def write(tmp: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


#: (the sweep file, the text its one-line message must contain after the file name)
BAD = {
    "unknown-name": (
        BASE.replace("sensor.noise_variance", "sensor.noise_varianse"),
        'arms.ii: grid name "sensor.noise_varianse": sensor (Sensor) has no parameter or unconnected '
        "input 'noise_varianse'",
    ),
    "unknown-instance": (
        BASE.replace("sensor.noise_variance", "controller.kp"),
        "arms.ii: grid name \"controller.kp\": the scenario has no instance 'controller'",
    ),
    "connected-input": (
        BASE.replace("sensor.noise_variance", "observer.u"),
        "has no parameter or unconnected input 'u'",
    ),
    "unknown-set": (
        BASE.replace("observer.alpha1", "observer.alpha9"),
        'arms.sm.set."observer.alpha9": observer (SMObserverPendulum) has no parameter',
    ),
    "empty-grid": (BASE.split("[grid]")[0] + "[grid]\n", "grid: an empty grid"),
    "empty-axis": (BASE.replace("{ log = [1e-8, 1e-6], n = 3 }", "[]"), 'grid."sensor.noise_variance": an empty axis'),
    "zero-points": (BASE.replace("n = 3", "n = 0"), 'grid."sensor.noise_variance".n: expected at least 1 value'),
    "log-of-zero": (BASE.replace("[1e-8, 1e-6]", "[0.0, 1e-6]"), "a log-spaced axis needs positive ends"),
    "repeated": (BASE.replace("{ log = [1e-8, 1e-6], n = 3 }", "[1e-8, 1e-8]"), "the values repeat"),
    "bad-axis": (
        BASE.replace("{ log = [1e-8, 1e-6], n = 3 }", "{ geometric = [1e-8, 1e-6], n = 3 }"),
        "expected a list of numbers, { linear = [a, b], n = k } or { log = [a, b], n = k }",
    ),
    "unknown-distribution": (
        BASE + '[sample]\nn = 4\n"plant.theta1" = { gauss = [5.0, 1.0] }\n',
        'sample."plant.theta1": expected one of { uniform = [a, b] }',
    ),
    "reversed-uniform": (
        BASE + '[sample]\nn = 4\n"plant.theta1" = { uniform = [6.0, 4.0] }\n',
        'sample."plant.theta1".uniform: expected [low, high] with low < high',
    ),
    "negative-sd": (
        BASE + '[sample]\nn = 4\n"plant.theta1" = { normal = [5.0, -1.0] }\n',
        "the standard deviation must be positive",
    ),
    "bad-method": (
        BASE + '[sample]\nn = 4\nmethod = "halton"\n"plant.theta1" = { uniform = [4.0, 6.0] }\n',
        "sample.method: expected one of random, lhs, sobol",
    ),
    "sampled-integer": (
        BASE + '[sample]\nn = 4\n"source.kind" = { uniform = [0.0, 1.0] }\n',
        "source.kind is an integer parameter and cannot be sampled",
    ),
    "integer-value": (
        BASE.replace("{ log = [1e-8, 1e-6], n = 3 }", "[0.0, 1e-6]").replace("sensor.noise_variance", "source.kind"),
        "source.kind is an integer parameter, got 1e-06",
    ),
    "both": (
        BASE + '[sample]\nn = 4\n"sensor.noise_variance" = { uniform = [0.0, 1.0] }\n',
        "arms.ii: 'sensor.noise_variance' is both in the grid and in the sample",
    ),
    "unknown-metric": (
        BASE.replace("seeds = 2", 'seeds = 2\nmetrics = ["rms_tracking_error"]'),
        "metrics[0]: 'rms_tracking_error' is not a metric of any arm",
    ),
    "bad-seeds": (BASE.replace("seeds = 2", "seeds = [3, 3]"), "seeds: expected a non-empty list of distinct"),
    "no-seeds": (BASE.replace("seeds = 2", "seeds = 0"), "seeds: expected at least 1"),
    "unknown-field": (BASE.replace("seeds = 2", "seeds = 2\nrepeats = 3"), "top level: unknown field 'repeats'"),
    "arm-field": (
        BASE.replace('scenario = "t1-sine-ii"', 'scenario = "t1-sine-ii"\nsets = 1'),
        "arms.ii: unknown field 'sets'",
    ),
    "no-scenario": (BASE.replace('"t1-sine-ii"', '"t1-sine-iii"'), "arms.ii.scenario: no scenario 't1-sine-iii'"),
    "no-arms": ('name = "s"\n[grid]\n"a.b" = [1.0]\n', "arms: a sweep needs at least one [arms.NAME] table"),
    "bad-name": (BASE.replace("sensor.noise_variance", "noise"), "'noise' is neither an \"instance.variable\" name"),
    "scale-of-zero": (
        BASE.replace("[grid]", '[scales]\nx0 = ["observer.x2_hat_start"]\n[grid]\nx0 = [1.0, 2.0]'),
        'scale "x0": observer.x2_hat_start is 0.0 in the arm',
    ),
    "bad-window": (BASE.replace("[0.5, inf]", "[2.0, 1.0]"), "window: expected [start, end]"),
    "syntax": (BASE.replace("seeds = 2", "seeds == 2"), "TOML syntax error"),
}


@pytest.mark.parametrize("case", BAD)
def test_a_bad_sweep_file_is_one_line_naming_file_and_field(case, tmp_path, capsys):
    text, expected = BAD[case]
    path = write(tmp_path, text, f"{case}.toml")
    assert cli.main(["sweep", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"frictwin: error: {path}: "), err
    assert expected in err, err
    assert not (tmp_path / "out").exists()  # nothing ran, nothing written


def test_the_process_exits_2_without_a_traceback(tmp_path):
    path = write(tmp_path, BAD["unknown-name"][0])
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "sweep", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    missing = subprocess.run(
        [sys.executable, "-m", "orchestrator", "sweep", "no-such-sweep"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert missing.returncode == 2 and "sweep 'no-such-sweep': no such sweep (shipped: " in missing.stderr


def test_options_are_checked(tmp_path, capsys):
    path = write(tmp_path, BASE)
    assert cli.main(["sweep", str(path), "--workers", "0"]) == 2
    assert "--workers: expected at least 1" in capsys.readouterr().err
    assert cli.main(["sweep", str(path), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "a cluster given by --scheduler has its own workers" in capsys.readouterr().err
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("run\nii-x-s1\n")
    assert cli.main(["sweep", str(path), "-o", str(out), "--workers", "1"]) == 2
    assert "holds the results of an earlier sweep; --resume continues it" in capsys.readouterr().err


def test_grid_axes_follow_numpy_spacings_and_the_design_is_full_factorial(tmp_path):
    text = BASE.replace(
        '"sensor.noise_variance" = { log = [1e-8, 1e-6], n = 3 }',
        '"sensor.noise_variance" = { log = [1e-10, 1e-3], n = 8 }\n'
        '"sensor.quantum" = { linear = [0.0, 0.002], n = 3 }\n',
    )
    sweep = load(write(tmp_path, text))
    ii = sweep.arms["ii"]
    assert ii.grid["sensor.noise_variance"] == list(np.logspace(-10, -3, 8)) or np.allclose(
        ii.grid["sensor.noise_variance"], np.logspace(-10, -3, 8), rtol=1e-14, atol=0
    )
    assert ii.grid["sensor.noise_variance"][0] == 1e-10 and ii.grid["sensor.noise_variance"][-1] == 1e-3
    assert ii.grid["sensor.quantum"] == [0.0, 0.001, 0.002]
    runs = points.expand(sweep)
    assert len(runs) == 2 * 8 * 3 * 2  # arms x noise x quantum x seeds
    assert [p.index for p in runs] == list(range(len(runs)))
    for arm in ("ii", "sm"):
        combos = {(p.values["sensor.noise_variance"], p.values["sensor.quantum"], p.seed) for p in runs if p.arm == arm}
        assert combos == {
            (a, b, s) for a in ii.grid["sensor.noise_variance"] for b in (0.0, 0.001, 0.002) for s in (1, 2)
        }
    assert len({p.run for p in runs}) == len(runs)


def test_run_ids_are_stable_and_a_point_keeps_its_id_when_others_are_added(tmp_path):
    before = points.expand(load(write(tmp_path, BASE)))
    wider = BASE.replace("{ log = [1e-8, 1e-6], n = 3 }", "[1e-8, 1e-7, 1e-6, 1e-5]").replace(
        "seeds = 2", "seeds = [2, 1, 7]"
    )
    after = points.expand(load(write(tmp_path, wider, "wider.toml")))
    ids = {(p.arm, p.values["sensor.noise_variance"], p.seed): p.run for p in after}
    for p in before:
        assert ids[(p.arm, p.values["sensor.noise_variance"], p.seed)] == p.run
    assert len(set(ids.values())) == len(after) == 2 * 4 * 3
    assert all(p.run.startswith(f"{p.arm}-") and p.run.endswith(f"-s{p.seed}") for p in after)


def test_a_seed_sets_the_scenario_seed_and_every_seed_parameter(tmp_path):
    sweep = load(write(tmp_path, BASE))
    p = next(p for p in points.expand(sweep) if p.arm == "sm" and p.seed == 2)
    s = points.scenario_for(p, sweep.probes["sm"], sweep.scales)
    assert s.seed == 2 and s.instances["sensor"].parameters["seed"] == 2
    assert s.instances["sensor"].parameters["noise_variance"] == p.values["sensor.noise_variance"]
    assert s.instances["observer"].parameters["alpha1"] == 12.0
    assert s.stop_ns == 1_000_000_000
    assert sweep.probes["sm"].scenario.instances["sensor"].parameters == {}  # the arm's scenario is untouched
    listed = load(write(tmp_path, BASE.replace("seeds = 2", "seeds = 2\nseed_parameters = []"), "none.toml"))
    p = points.expand(listed)[1]
    s = points.scenario_for(p, listed.probes[p.arm], listed.scales)
    assert s.seed == p.seed and "seed" not in s.instances["sensor"].parameters


def test_the_scenarios_of_points_share_only_what_none_of_them_sets(tmp_path):
    """``scenario_for`` copies the instances a point sets values of and shares the rest with the
    arm's scenario (so a task pickles it once): every scenario holds its own values, the arm's is
    untouched, and a batch of them pickles smaller than deep copies."""
    import copy
    import pickle

    sweep = load(write(tmp_path, BASE))
    model = sweep.probes["sm"]
    before = copy.deepcopy(model.scenario)
    made = [(p, points.scenario_for(p, model, sweep.scales)) for p in points.expand(sweep) if p.arm == "sm"]
    for p, s in made:
        assert s.seed == p.seed and s.instances["sensor"].parameters == {
            "noise_variance": p.values["sensor.noise_variance"],
            "seed": p.seed,
        }
        assert s.instances["sensor"] is not model.scenario.instances["sensor"]
        assert s.instances["plant"] is model.scenario.instances["plant"] and s.connections is model.scenario.connections
    assert pickle.dumps(model.scenario) == pickle.dumps(before)
    assert [pickle.loads(pickle.dumps(s)).instances["sensor"].parameters for _, s in made] == [
        s.instances["sensor"].parameters for _, s in made
    ]
    shared, deep = pickle.dumps([s for _, s in made]), pickle.dumps([copy.deepcopy(s) for _, s in made])
    assert len(shared) < 0.6 * len(deep)  # 6 scenarios; 31 in a task: 8.8 KB against 24.5


def test_a_scale_multiplies_each_member_by_its_value_in_the_arm(tmp_path):
    text = BASE.replace(
        "[grid]",
        '[scales]\nobs = ["observer.vartheta", "plant.vartheta"]\n'
        'mass = ["observer.m"]\n[grid]\nobs = [0.5, 2.0]\nmass = [1.1]',
    )
    sweep = load(write(tmp_path, text))
    scenario = tomllib.loads((SCENARIO_DIR / "t1-sine-ii.toml").read_text())
    vartheta = scenario["instances"]["observer"]["parameters"]["vartheta"]
    assert vartheta == scenario["instances"]["plant"]["parameters"]["vartheta"] == 50.0
    for p in points.expand(sweep):
        s = points.scenario_for(p, sweep.probes[p.arm], sweep.scales)
        assert s.instances["observer"].parameters["vartheta"] == vartheta * p.values["obs"]
        assert s.instances["plant"].parameters["vartheta"] == vartheta * p.values["obs"]
        assert s.instances["observer"].parameters["m"] == 22.4466 * 1.1  # the model's start value (Table 1)


def unit_cube(method: str, n: int, d: int = 2) -> np.ndarray:
    sample = definitions.Sample(
        n, method, 5, [definitions.Distribution(f"a.x{j}", "uniform", 0.0, 1.0) for j in range(d)]
    )
    return np.array([[p[f"a.x{j}"] for j in range(d)] for p in sampling.sampled_values(sample)])


@pytest.mark.parametrize("method", ["random", "lhs", "sobol"])
def test_sampled_points_are_seeded_and_fill_the_unit_cube(method):
    u = unit_cube(method, 64)
    assert u.shape == (64, 2) and np.all((u > 0) & (u < 1))
    assert np.array_equal(u, unit_cube(method, 64))  # the seed fixes them
    if method == "lhs":  # one point in each of the n equal strata of every dimension
        for j in range(2):
            assert sorted(np.floor(u[:, j] * 64).astype(int)) == list(range(64))
    if method == "sobol":  # 64 = 2^6 scrambled Sobol' points: every dyadic box of volume 1/64 holds one
        boxes = {(int(a * 8), int(b * 8)) for a, b in u}
        assert len(boxes) == 64


def test_distributions_map_the_unit_coordinates():
    n = 4096
    sample = definitions.Sample(
        n,
        "sobol",
        3,
        [
            definitions.Distribution("a.x", "normal", 330.0, 30.0),
            definitions.Distribution("a.y", "loguniform", 1e-3, 1e1),
            definitions.Distribution("a.z", "uniform", 4.0, 6.5),
        ],
    )
    values = sampling.sampled_values(sample)
    x, y, z = (np.array([v[k] for v in values]) for k in ("a.x", "a.y", "a.z"))
    assert abs(x.mean() - 330.0) < 3 * 30 / math.sqrt(n) and abs(x.std() / 30.0 - 1) < 0.03
    assert abs(np.mean(np.abs(x - 330.0) < 30.0) - 0.6827) < 0.02  # one sigma
    assert y.min() >= 1e-3 and y.max() <= 1e1 and abs(np.mean(y < 1e-1) - 0.5) < 0.02  # half below the log midpoint
    assert z.min() >= 4.0 and z.max() <= 6.5 and abs(z.mean() - 5.25) < 0.02


def test_the_shipped_sweeps_are_valid():
    for name in definitions.SHIPPED.names():
        sweep = load(name)
        runs = points.expand(sweep)
        assert runs and len({p.run for p in runs}) == len(runs), name
    assert set(definitions.SHIPPED.names()) >= {"noise-robustness", "t2-gains", "friction-mismatch", "hydro-sm-gains"}
