"""The paper's studies, shortened: every study runs from the command line, writes its logs,
metrics, report and figures, and its qualitative findings are asserted from the logs.

The logs are decoded here with mcap's own reader (not orchestrator.logs.reader), and the metrics are
recomputed from them with independent code (two-sided FFT, direct eigenvalues).
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator import cli
from orchestrator.paths import ROOT, SCENARIO_DIR, STUDY_DIR
from orchestrator.studies import definitions
from orchestrator.studies import runner as studies

SHORT = 10.0  # seconds: every run capped at this (the hydro runs last 2 s anyway)
TRUE_THETA = {"Pendulum": (5.317, 11.6403), "HydroMechanical": (0.01, 0.01)}  # paper Table 1, Sec. 6.2
PAPER_FIGURES = {3, 4, 5, 6, 8, 9, 10, 11, 12, 13, 14, 15, 16, 20, 21}


def decode(path: Path) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, str]]]:
    """topic -> field -> values (with 't'), and the metadata records, by mcap's reader."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        rows: dict[str, list[dict]] = {}
        for _, channel, message in reader.iter_messages():
            rows.setdefault(channel.topic.strip("/"), []).append(json.loads(message.data))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    topics = {name: {k: np.array([r[k] for r in rs]) for k in rs[0]} for name, rs in rows.items()}
    return topics, meta


def metadata(path: Path) -> dict[str, dict[str, str]]:
    """The metadata records alone (from the summary section, no message decoded)."""
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def definition(name: str) -> dict:
    return tomllib.loads((STUDY_DIR / f"{name}.toml").read_text())


def family(meta: dict) -> str:
    return "sm" if meta["frictwin.run"]["observer.model"].startswith("SM") else "ii"


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("studies")
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "study", "all", "-o", str(out), "--stop-time", str(SHORT)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    (out / "stdout.txt").write_text(proc.stdout)
    return out


def metrics(results: Path, study: str) -> dict:
    data = json.loads((results / study / "metrics.json").read_text())
    assert data["study"] == study
    return data["runs"]


def test_all_writes_every_study_with_the_interface_layout(results):
    summary = (results / "summary.md").read_text()
    printed = (results / "stdout.txt").read_text()
    figure_numbers = set()
    for name in definitions.ORDER:
        spec = definition(name)
        runs = metrics(results, name)
        assert set(runs) == set(spec["runs"])
        report = (results / name / "report.md").read_text()
        for run, m in runs.items():
            assert (results / name / f"{run}.mcap").is_file()
            assert f"| {name} | {run} | {m['status']} |" in summary and f"| {name} | {run} |" in printed
            meta = metadata(results / name / f"{run}.mcap")
            model = meta["frictwin.run"]["plant.model"]
            closed = meta["frictwin.run"].get("controller.model") is not None
            required = {
                "rms_speed_error",
                "max_abs_u",
                "u_total_variation",
                "chattering_index",
                "excitation_lambda_min",
            }
            required |= {"final_theta1_error", "final_theta2_error"} if model == "Pendulum" else set()
            required |= {"rms_tracking_error"} if closed else set()
            assert required <= set(m), (name, run, required - set(m))
        pngs = sorted(p.name for p in (results / name).glob("*.png"))
        assert "excitation-lambda-min.png" in pngs
        for png in pngs:
            assert (results / name / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert f"]({png})" in report
        figure_numbers |= {int(m.group(1)) for p in pngs if (m := re.match(r"fig(\d+)-", p))}
    assert figure_numbers == PAPER_FIGURES


def test_t1_every_ii_speed_error_is_below_every_sm_one(results):
    for name in ("t1-sine", "t1-square"):
        runs = metrics(results, name)
        by_family = {"ii": [], "sm": []}
        for run, m in runs.items():
            by_family[family(metadata(results / name / f"{run}.mcap"))].append(m["rms_speed_error"])
        assert by_family["ii"] and by_family["sm"]
        assert max(by_family["ii"]) < min(by_family["sm"]), (name, by_family)


def test_t2_sm_control_chatters_more_than_ii(results):
    for name, pairs in (("t2-tracking", (("ii", "sm"), ("ii-encoder", "sm-encoder"))), ("t2-rich", (("ii", "sm"),))):
        runs = metrics(results, name)
        for ii, sm in pairs:
            assert runs[sm]["chattering_index"] > runs[ii]["chattering_index"], (name, ii, sm)
            assert runs[sm]["u_total_variation"] > runs[ii]["u_total_variation"], (name, ii, sm)


def test_hydro1_sm_stays_finite_and_original_c4_is_reported_as_it_ran(results):
    topics, meta = decode(results / "hydro-1" / "sm.mcap")
    assert meta["frictwin.result"]["status"] == "completed"
    assert all(np.isfinite(v).all() for v in topics["observer"].values())
    assert float(topics["observer"]["t"][-1]) == pytest.approx(2.0)
    original = metrics(results, "hydro-1")["sm-original-c4"]
    topics, meta = decode(results / "hydro-1" / "sm-original-c4.mcap")
    assert original["status"] == meta["frictwin.result"]["status"] in ("completed", "diverged")
    largest = max(float(np.max(np.abs(v))) for k, v in topics["observer"].items() if k != "t")
    assert original["max_abs_estimate"] == pytest.approx(largest, rel=1e-12)


def test_noise_raises_sm_errors_far_more_than_ii(results):
    runs = metrics(results, "hydro-2")
    ii, sm = runs["ii"], runs["sm"]
    for run, base in (("ii", "ii-noise-free"), ("sm", "sm-noise-free")):
        for key in ("rms_speed_error", "rms_x3_error", "rms_accel_error"):
            if key in runs[run]:
                assert runs[run][f"{key}_ratio"] == pytest.approx(runs[run][key] / runs[base][key], rel=1e-12)
    assert sm["rms_speed_error_ratio"] > 10 * ii["rms_speed_error_ratio"] > 10
    assert sm["rms_accel_error_ratio"] > 10
    # the paper's "very strong chattering" against "smooth": the high-frequency share of the errors
    assert sm["speed_error_chattering_index"] > 10 * ii["speed_error_chattering_index"]


def test_noisy_runs_are_reproducible(tmp_path):
    study = definitions.load("hydro-2")
    a = studies.simulate(study.runs["sm"], tmp_path / "a.mcap", study.excitation_window)[1]
    b = studies.simulate(study.runs["sm"], tmp_path / "b.mcap", study.excitation_window)[1]
    assert np.array_equal(a.series["x2_hat"], b.series["x2_hat"])
    clean = studies.simulate(study.runs["sm-noise-free"], tmp_path / "c.mcap", study.excitation_window)[1]
    assert not np.array_equal(a.series["x2_hat"], clean.series["x2_hat"])


def two_sided_high_fraction(x: np.ndarray, fs: float, cutoff: float = 50.0) -> float:
    y = (x - x.mean()) * np.hanning(len(x))
    power = np.abs(np.fft.fft(y)) ** 2
    return float(power[np.abs(np.fft.fftfreq(len(x), 1 / fs)) > cutoff].sum() / power.sum())


@pytest.mark.parametrize(
    "study, run",
    [
        ("t1-sine", "ii"),
        ("t1-square", "sm"),
        ("t2-tracking", "sm"),
        ("t2-rich", "ii"),
        ("hydro-2", "sm"),
        ("hydro-2", "ii"),
    ],
)
def test_metrics_match_a_direct_recomputation_from_the_log(results, study, run):
    m = metrics(results, study)[run]
    topics, meta = decode(results / study / f"{run}.mcap")
    spec = definition(study)
    stop = float(meta["frictwin.run"]["stop_time"])
    assert stop == min(SHORT, tomllib.loads((SCENARIO_DIR / spec["runs"][run]["scenario"]).read_text())["stop_time"])
    start, end = spec["window"]
    start, end = (start, min(end, stop)) if start < min(end, stop) else (stop / 2, min(end, stop))
    assert (m["window_start"], m["window_end"]) == (start, end)
    plant, obs = topics["plant"], topics["observer"]
    t = plant["t"]
    w = (t >= start) & (t <= end)
    speed = obs["zeta2_hat"] if "zeta2_hat" in obs else obs["x2_hat"]
    assert m["rms_speed_error"] == pytest.approx(math.sqrt(np.mean((speed - plant["x2"])[w] ** 2)), rel=1e-9)
    model = meta["frictwin.run"]["plant.model"]
    if "theta1_hat" in obs:
        for i, key in enumerate(("theta1", "theta2")):
            assert m[f"final_{key}_error"] == pytest.approx(obs[f"{key}_hat"][-1] - TRUE_THETA[model][i], abs=1e-12)
    u = (topics["controller"] if "controller" in topics else topics["source"])["u"]
    assert m["max_abs_u"] == pytest.approx(np.abs(u[w]).max(), rel=1e-12)
    assert m["u_total_variation"] == pytest.approx(np.abs(np.diff(u[w])).sum() / (end - start), rel=1e-9)
    fs = 1 / float(meta["frictwin.run"]["step_size"])
    if "controller" in topics:
        e1 = plant["x1"] - topics["reference"]["xd"]
        assert m["rms_tracking_error"] == pytest.approx(math.sqrt(np.mean(e1[w] ** 2)), rel=1e-9)
        assert m["mean_tracking_error"] == pytest.approx(np.mean(e1[w]), rel=1e-9, abs=1e-15)
        assert m["chattering_index"] == pytest.approx(two_sided_high_fraction(u[w], fs), rel=1e-6, abs=1e-15)
    else:
        assert m["chattering_index"] == pytest.approx(two_sided_high_fraction(speed[w], fs), rel=1e-6, abs=1e-15)
    if "x3_hat" in obs:
        assert m["rms_x3_error"] == pytest.approx(math.sqrt(np.mean((obs["x3_hat"] - plant["x3"])[w] ** 2)), rel=1e-9)
    if "zeta3_hat" in obs:
        err = obs["zeta3_hat"] - plant["x2_dot"]
        assert m["rms_accel_error"] == pytest.approx(math.sqrt(np.mean(err[w] ** 2)), rel=1e-9)


def test_excitation_is_the_smallest_eigenvalue_of_the_windowed_regressor_gram():
    from orchestrator.studies.metrics import excitation

    t = np.arange(0.0, 6.0, 1e-3)
    x2 = 2.0 * np.sin(5 * t) + 0.3 * np.sin(13 * t)
    span, vartheta = 1.2, 50.0
    lam_min, lam_max = excitation(t, x2, vartheta, span)
    assert np.isnan(lam_min[t < span - 1e-9]).all() and np.isfinite(lam_min[t >= span]).all()
    phi = np.stack([x2, np.tanh(vartheta * x2)])
    for k in (1500, 3333, 5999):
        sel = (t >= t[k] - span - 1e-9) & (t <= t[k])
        gram = np.array([[np.trapezoid(phi[i, sel] * phi[j, sel], t[sel]) for j in range(2)] for i in range(2)])
        assert (lam_min[k], lam_max[k]) == pytest.approx(tuple(np.linalg.eigvalsh(gram / span)), rel=1e-9)
    # a constant regressor spans one direction only: λmin = 0
    flat, _ = excitation(t, np.full(len(t), 3.0), vartheta, span)
    assert np.nanmax(flat) < 1e-9


def test_divergent_run_is_detected_and_reported_with_its_log(tmp_path, capsys):
    study = tmp_path / "unstable.toml"
    study.write_text(f"""
name = "unstable"
window = [0.5, inf]
[runs.negative-kv]
scenario = "{SCENARIO_DIR / "t2-tracking-ii.toml"}"
set = ["controller.kv=-1100"]
stop_time = 2.0
[runs.nominal]
scenario = "t2-tracking-ii.toml"
stop_time = 1.0
[[figures]]
file = "tracking.png"
panels = [{{ signal = "e1", runs = ["negative-kv", "nominal"] }}]
""")
    code = cli.main(["study", str(study), "-o", str(tmp_path / "out"), "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 0  # a divergence is a finding of the study, not a failure of the command
    runs = metrics(tmp_path / "out", "unstable")
    assert runs["negative-kv"]["status"] == "diverged" and runs["nominal"]["status"] == "completed"
    assert "unstable/negative-kv diverged" in err
    topics, meta = decode(tmp_path / "out" / "unstable" / "negative-kv.mcap")  # a finished, readable log
    assert meta["frictwin.result"]["status"] == "diverged"
    assert 0 < float(topics["plant"]["t"][-1]) < 2.0
    assert "diverged" in (tmp_path / "out" / "unstable" / "report.md").read_text()
    assert (tmp_path / "out" / "unstable" / "tracking.png").is_file()


@pytest.mark.parametrize(
    "text, field",
    [
        (
            'name = "x"\n[runs.a]\nscenario = "t1-sine-ii.toml"\nwindoww = [1.0, 2.0]\n',
            "runs.a: unknown field 'windoww'",
        ),
        ('[runs.a]\nscenario = "nope.toml"\n', "runs.a.scenario"),
        ('[runs.a]\nscenario = "t1-sine-ii.toml"\nset = ["sensor.quantum"]\n', "runs.a: --set"),
        (
            '[runs.a]\nscenario = "t1-sine-ii.toml"\n[[figures]]\nfile = "f.png"\n'
            'panels = [{ signal = "speed", runs = ["b"] }]\n',
            "figures[0].panels[0].runs",
        ),
        (
            '[runs.a]\nscenario = "t1-sine-ii.toml"\n[[figures]]\nfile = "f.png"\n'
            'panels = [{ signal = "sped", runs = ["a"] }]\n',
            "figures[0].panels[0].signal",
        ),
        ('window = [5.0, 1.0]\n[runs.a]\nscenario = "t1-sine-ii.toml"\n', "window"),
        ('[runs.a]\nscenario = "t1-sine-ii.toml"\nbaseline = "a"\n', "runs.a.baseline"),
    ],
)
def test_bad_study_definition_is_a_one_line_error(tmp_path, capsys, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert cli.main(["study", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(path) in err and field in err, err
    assert not (tmp_path / "out").exists()


def test_unknown_study_name_lists_the_known_ones(capsys):
    assert cli.main(["study", "t3-nothing"]) == 2
    err = capsys.readouterr().err
    assert "t3-nothing" in err and all(name in err for name in definitions.ORDER)
