"""Cross-checks in engines none of us wrote: fmpy's simulate_ssp, libcosim and Ecos run our
scenarios exported to SSP; their results, brought into MCAP, must match our master's ``jacobi``
runs (1e-9 relative to each signal's largest value for the smooth systems; for the sliding-mode
observer bit for bit where two engines share a time base, else RMS errors within 1%).
OMSimulator's command line and Python API (when built: ``$OMSIMULATOR_HOME``) run the same
archives as our ``ordered`` runs, its command line every shipped scenario's without a warning; its
own SSPs of our FMUs run in our master as the scenario does.
Where an engine cannot run a case, the test checks and records the engine's own message. The
engine snippets of docs/interop.md are executed here too."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import AFTER_STEP, run
from orchestrator.cosim.timebase import NS
from orchestrator.interop import engines, ssp_export, ssp_import
from orchestrator.logs import compare as cmp
from orchestrator.logs.reader import read_log
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.support import shipped

SMOOTH = ["t1-sine-ii", "hydro-1-ii"]
SM = "t1-sine-sm-good-prior"
T2 = "t2-tracking-ii"
RUNS = [("fmpy", 2), ("libcosim", 2), ("ecos", 2), ("ecos", 3)]
FRICTWIN = [sys.executable, "-m", "orchestrator"]
FEEDTHROUGH = {"t1-sine-ii": ["plant.u_applied", "sensor.y", "observer.x2_hat", "observer.theta1_hat"]}


def need(engine: str) -> None:
    reason = engines.missing(engine)
    if reason:
        pytest.skip(reason)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("engines")


@cache
def _archive(work: Path, name: str, fmi: int, version: str = "1.0") -> Path:
    return ssp_export.export(
        sc.load(SCENARIO_DIR / f"{name}.toml"), work / f"{name}-fmi{fmi}-ssp{version}.ssp", fmi=fmi, version=version
    )


@cache
def _master(work: Path, name: str, fmi: int, sample: str) -> Path:
    """Our master's jacobi run of the exported archive (the same FMU files the engines load)."""
    s = ssp_import.load(_archive(work, name, fmi))
    s.coupling = "jacobi"
    out = work / f"{name}-fmi{fmi}-master-{sample}.mcap"
    run(s, [McapRecorder(out)], sample=sample)
    return out


@cache
def _ordered(work: Path, name: str, fmi: int, version: str) -> Path:
    """Our master's run of the exported archive as it says (``ordered``, our annotation)."""
    s = ssp_import.load(_archive(work, name, fmi, version))
    assert s.coupling == "ordered"
    out = work / f"{name}-fmi{fmi}-ssp{version}-master-ordered.mcap"
    run(s, [McapRecorder(out)])
    return out


@cache
def _engine(work: Path, engine: str, name: str, fmi: int, stop_time: float | None = None, version: str = "1.0"):
    archive = _archive(work, name, fmi, version)
    results = engines.run(engine, archive, stop_time)
    path = engines.to_log(results, work / f"{name}-fmi{fmi}-ssp{version}-{engine}-{stop_time}.mcap", archive)
    return results, path


def max_rel(a: Path, b: Path, until_ns: int | None = None) -> dict[str, float]:
    """max |a-b| / max |b| per signal on the common stamps (up to ``until_ns``)."""
    la, lb = read_log(a), read_log(b)
    if until_ns is None:
        return {d.signal: d.max_rel for d in cmp.compare(la, lb)}
    out = {}
    for spec in cmp.common_signals(la, lb):
        (ta, va), (tb, vb) = la.signal(spec), lb.signal(spec)
        common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
        keep = common <= until_ns
        out[spec] = float(np.max(np.abs(va[ia][keep] - vb[ib][keep])) / np.max(np.abs(vb[ib][keep])))
    return out


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("name", SMOOTH)
@pytest.mark.parametrize("engine,fmi", RUNS)
def test_smooth_systems_agree_to_1e_9_on_every_signal(work, engine, fmi, name, record_property):
    need(engine)
    results, log = _engine(work, engine, name, fmi)
    assert results.status == "completed", results.message
    master = _master(work, name, fmi, engines.SAMPLE[engine])
    diffs = max_rel(log, master)
    record_property("max_rel", max(diffs.values()))
    assert set(diffs) == {f"{n.strip('/')}.{f}" for n, t in read_log(master).topics.items() for f in t.fields}
    assert max(diffs.values()) <= 1e-9, {k: v for k, v in diffs.items() if v > 1e-9}
    steps = sc.load(SCENARIO_DIR / f"{name}.toml").n_steps
    assert len(read_log(log).topic("plant").times_ns) == steps + (engine != "fmpy")  # fmpy has no t = 0 row


@pytest.mark.slow
@pytest.mark.engines
def test_ecos_reports_feedthrough_outputs_after_the_transfer(work):
    """Against our after-step samples Ecos differs exactly in the direct-feedthrough outputs."""
    need("ecos")
    _, log = _engine(work, "ecos", "t1-sine-ii", 2)
    diffs = max_rel(log, _master(work, "t1-sine-ii", 2, AFTER_STEP))
    assert all(diffs[s] > 1e-6 for s in FEEDTHROUGH["t1-sine-ii"])
    assert all(diffs[s] <= 1e-9 for s in ("source.u", "plant.x1", "plant.x2"))


def _rms(log: Path, a: str, b: str) -> float:
    lg = read_log(log)
    return float(np.sqrt(np.mean((lg.signal(a)[1] - lg.signal(b)[1]) ** 2)))


SM_METRICS = [("observer.x2_hat", "plant.x2"), ("observer.x1_hat", "plant.x1")]


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("engine,fmi", RUNS)
def test_sliding_mode_observer_metrics_agree_within_1_percent(work, engine, fmi, record_property):
    """No engine shares our master's time base exactly (libcosim passes h = t_{k+1} - t_k, we pass
    the step; fmpy and Ecos accumulate t += h), so the metrics criterion applies here."""
    need(engine)
    results, log = _engine(work, engine, SM, fmi)
    assert results.status == "completed", results.message
    master = _master(work, SM, fmi, engines.SAMPLE[engine])
    for a, b in SM_METRICS:
        ours, theirs = _rms(master, a, b), _rms(log, a, b)
        assert abs(theirs - ours) <= 0.01 * ours, (a, ours, theirs)
    record_property("max_rel", max(max_rel(log, master).values()))


@pytest.mark.slow
@pytest.mark.engines
def test_sliding_mode_runs_are_bit_for_bit_where_time_bases_agree(work):
    """fmpy and Ecos both accumulate t += h: identical on every output that is not direct
    feedthrough (the SM observer's are not); Ecos on FMI 2 and FMI 3 FMUs: identical everywhere."""
    for engine in ("fmpy", "ecos"):
        need(engine)
    fm, ec2, ec3 = (read_log(_engine(work, e, SM, f)[1]) for e, f in [("fmpy", 2), ("ecos", 2), ("ecos", 3)])
    assert fm.topic("observer").times_ns[0] == ec2.topic("observer").times_ns[1]
    for inst, var in [
        ("source", "u"),
        ("plant", "x1"),
        ("plant", "x2"),
        ("observer", "x1_hat"),
        ("observer", "x2_hat"),
        ("observer", "theta1_hat"),
        ("observer", "theta2_hat"),
    ]:
        assert np.array_equal(fm.topic(inst)[var], ec2.topic(inst)[var][1:]), (inst, var)
    for topic, data in ec2.topics.items():
        for var, values in data.fields.items():
            assert np.array_equal(values, ec3.topics[topic][var]), (topic, var)


def test_t2_under_jacobi_diverges_in_our_master(work):
    for fmi in (2, 3):
        master = read_log(_master(work, T2, fmi, AFTER_STEP))
        assert master.status == "diverged" and "integrator failed" in master.metadata["frictwin.result"]["message"]
        assert master.topic("plant").times_ns[-1] == 1_096_000_000


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("engine,fmi", RUNS)
def test_t2_under_jacobi_fails_at_the_same_step_in_every_engine(work, engine, fmi, record_property):
    """kv = 1100 at 1 ms is unstable under pure Jacobi coupling: our master stops when the
    observer's integrator fails on the step from t = 1.096 s; so do libcosim and fmpy. Ecos does
    not notice the failed doStep and goes on. Up to t = 1 s all agree to 1e-9 (the last 96 ms
    amplify last-bit time differences together with the diverging states)."""
    need(engine)
    results, log = _engine(work, engine, T2, fmi)
    record_property("engine_message", results.message)
    if engine == "libcosim":
        assert results.status == "error" and "integrator failed" in results.message and "t=1.096" in results.message
        assert results.times_ns[-1] == 1_096_000_000
    elif engine == "fmpy":
        assert results.status == "error" and "fmi2DoStep failed with status 3" in results.message
        _, log = _engine(work, "fmpy", T2, 2, 1.096)  # the part before the failure
    else:
        assert results.status == "completed" and results.times_ns[-1] == 60_000_000_000  # no failure seen
    diffs = max_rel(log, _master(work, T2, fmi, engines.SAMPLE[engine]), until_ns=1_000_000_000)
    assert max(diffs.values()) <= 1e-9, max(diffs.items(), key=lambda kv: kv[1])


UNSUPPORTED = [
    ("fmpy", 3, "1.0", "Cannot find shared library"),
    ("fmpy", 3, "2.0", "The value '2.0' is not accepted by the pattern"),
    ("libcosim", 3, "1.0", "Unsupported FMI version for FMU"),
    ("ecos", 3, "2.0", "Unsupported SSP version: '2.0'!"),
]


@pytest.mark.engines  # quick: each engine refuses at once
@pytest.mark.parametrize("engine,fmi,version,message", UNSUPPORTED)
def test_what_an_engine_cannot_run_is_reported_with_its_own_message(
    work, engine, fmi, version, message, record_property
):
    need(engine)
    results = engines.run(engine, _archive(work, "hydro-1-ii", fmi, version))
    record_property("engine_message", results.message)
    assert results.status == "error" and len(results.times_ns) == 0
    assert message in results.message, results.message


@pytest.mark.slow
@pytest.mark.engines
def test_logs_import_reads_fmpys_csv_at_full_precision(work, tmp_path):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv
    from fmpy.util import write_csv

    archive = _archive(work, "hydro-1-ii", 2)
    result = simulate_ssp(
        str(archive),
        stop_time=2.0 - 5e-4,
        step_size=1e-3,
        parameter_set=read_ssv(str(archive), resource="resources/params.ssv"),
    )
    write_csv(tmp_path / "fmpy.csv", result)
    proc = subprocess.run(
        FRICTWIN + ["logs", "import", tmp_path / "fmpy.csv", "--format", "fmpy-ssp", "-o", tmp_path / "fmpy.mcap"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert max(max_rel(tmp_path / "fmpy.mcap", _master(work, "hydro-1-ii", 2, AFTER_STEP)).values()) <= 1e-9
    bad = subprocess.run(
        FRICTWIN + ["logs", "import", tmp_path / "fmpy.csv", "--format", "ecos", "-o", tmp_path / "x.mcap"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "expected the columns iterations, time" in bad.stderr


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("fmt", ["libcosim", "ecos"])
def test_logs_import_reads_libcosims_and_ecos_csv(work, tmp_path, fmt):
    """Their CSV files hold 6 digits: libcosim 6 significant ones, Ecos 6 decimals."""
    import glob

    need(fmt)
    archive = _archive(work, "hydro-1-ii", 2)
    if fmt == "libcosim":
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver

        log_output_level(CosimLogLevel.FATAL)
        execution = CosimExecution.from_ssp_file(ssp_path=str(archive))
        (tmp_path / "lc").mkdir()
        observer = CosimObserver.create_to_dir(str(tmp_path / "lc"))
        execution.add_observer(observer)
        assert execution.simulate_until(target_time=2 * 10**9)
        del execution, observer  # flushes the files
        files = sorted(glob.glob(str(tmp_path / "lc" / "*.csv")))
        rtol, atol = 5.01e-6, 1e-300
    else:
        from ecospy import EcosSimulation

        sim = EcosSimulation(ssp_path=str(archive), step_size=1e-3)
        sim.add_csv_writer(str(tmp_path / "ecos.csv"))
        sim.init(parameter_set="params")
        sim.step(2000)
        sim.terminate()
        files = [str(tmp_path / "ecos.csv")]
        rtol, atol = 0.0, 5.01e-7
    out = tmp_path / f"{fmt}.mcap"
    proc = subprocess.run(
        FRICTWIN + ["logs", "import", *files, "--format", fmt, "-o", out], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    plant, ours = (
        read_log(out).topic("plant"),
        read_log(_master(work, "hydro-1-ii", 2, engines.SAMPLE[fmt])).topic("plant"),
    )
    assert np.array_equal(plant.times_ns, ours.times_ns)
    assert np.allclose(plant["x1"], ours["x1"], rtol=rtol, atol=atol)
    assert not np.array_equal(plant["x1"], ours["x1"])


# -- docs/interop.md's snippets ---------------------------------------------------------------

SECTION = (ROOT / "docs" / "interop.md").read_text().split("## Use frictwin parts in other tools")[1].split("\n## ")[0]
BLOCKS = re.findall(r"```(sh|python)\n(.*?)```", SECTION, re.S)


def _blocks(tag: str) -> list[tuple[str, str]]:
    return [(lang, code) for lang, code in BLOCKS if code.startswith(f"# {tag}")]


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("engine", ["fmpy", "libcosim", "ecos", "omsimulator"])
def test_readme_snippets_run(engine, tmp_path):
    need(engine)
    assert _blocks("setup") and _blocks(engine), f"docs/interop.md has no '# {engine}' snippet"
    # the snippets say .venv/bin/frictwin, run from a checkout: give them this interpreter's venv
    venv = Path(sys.prefix)
    if not (venv / "bin" / "frictwin").is_file():
        pytest.skip(f"the docs/interop.md snippets call .venv/bin/frictwin; {venv} has no bin/frictwin")
    os.symlink(venv, tmp_path / ".venv")
    for name in ("data", "fmus"):
        os.symlink(ROOT / name, tmp_path / name)
    from orchestrator.interop.engines import omsimulator

    env = {**os.environ, "PYTHONPATH": str(ROOT), omsimulator.HOME: str(omsimulator.home())}
    for lang, code in _blocks("setup") + _blocks(engine):
        command = ["bash", "-e", "-c", code] if lang == "sh" else [sys.executable, "-c", code]
        proc = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env)
        assert proc.returncode == 0, (code, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "ABOVE TOLERANCE" not in proc.stdout and " ok" in proc.stdout  # the last block compares


# -- OMSimulator (built from its sources, docs/interop.md#omsimulator) ------------------------

OMS = ["omsimulator", "omsimulator-api"]
OMS_RUNS = [(2, "1.0"), (3, "2.0"), (3, "1.0")]


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("name", SMOOTH + [SM, T2])
@pytest.mark.parametrize("fmi,version", OMS_RUNS)
@pytest.mark.parametrize("engine", OMS)
def test_omsimulator_runs_our_archives_as_our_ordered_master(work, engine, fmi, version, name, record_property):
    """Its fixed-step master steps every FMU, then feeds through in order: our ``ordered``, on an
    accumulated time base (t += h). Smooth systems agree to 1e-9 relative on every output; T2's
    high-gain loop amplifies the time base's last bits to 1e-7 over 60 s (1e-11 up to 1 s); the
    sliding-mode observer's RMS errors agree within 1%. T2 with FMI 3.0 FMUs: see the next test."""
    need(engine)
    if name == T2 and fmi == 3:
        pytest.skip(
            "OMSimulator 3.0 orders FMI 3.0 feedthrough wrongly: test_omsimulator_reads_fmi3_dependencies_as_indices"
        )
    results, log = _engine(work, engine, name, fmi, version=version)
    assert results.status == "completed", results.message
    master = _ordered(work, name, fmi, version)
    diffs = max_rel(log, master)
    record_property("max_rel", max(diffs.values()))
    assert set(diffs) == {f"{n.strip('/')}.{f}" for n, t in read_log(master).topics.items() for f in t.fields}
    assert np.array_equal(read_log(log).topic("plant").times_ns, read_log(master).topic("plant").times_ns)
    if name == SM:
        for a, b in SM_METRICS:
            ours, theirs = _rms(master, a, b), _rms(log, a, b)
            assert abs(theirs - ours) <= 0.01 * ours, (a, ours, theirs)
    elif name == T2:
        assert max(diffs.values()) <= 1e-7, max(diffs.items(), key=lambda kv: kv[1])
        assert max(max_rel(log, master, until_ns=1_000_000_000).values()) <= 1e-11
    else:
        assert max(diffs.values()) <= 1e-9, {k: v for k, v in diffs.items() if v > 1e-9}


SHIPPED_STOP = 2.0  # seconds of each shipped scenario (the hydraulic ones are 2 s long)
FMI3_ORDER = (
    "OMSimulator 3.0 misreads FMI 3.0 dependencies (test_omsimulator_reads_fmi3_dependencies_as_indices): "
    "it finds an algebraic loop in T2's FMI 3.0 FMUs, feeds it through wrongly or cannot initialise it"
)


@pytest.fixture(scope="module")
def measured(work) -> dict[str, Path]:
    need("omsimulator")  # its only user: nothing to record without it
    folder = work / "measured"
    folder.mkdir()
    return shipped.measured_logs(folder)


def _rms_rel(a: Path, b: Path) -> dict[str, float]:
    """RMS of a - b over the RMS of b, per signal, on the common stamps."""
    la, lb = read_log(a), read_log(b)
    out = {}
    for spec in cmp.common_signals(la, lb):
        (ta, va), (tb, vb) = la.signal(spec), lb.signal(spec)
        _, ia, ib = np.intersect1d(ta, tb, return_indices=True)
        out[spec] = float(np.sqrt(np.mean((va[ia] - vb[ib]) ** 2) / max(np.mean(vb[ib] ** 2), 1e-300)))
    return out


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("fmi,version", [(2, "1.0"), (3, "2.0")])
@pytest.mark.parametrize("name", shipped.NAMES)
def test_omsimulators_command_line_runs_every_shipped_scenario_as_exported(
    work, measured, name, fmi, version, record_property
):
    """Every shipped scenario, exported as it is (2 s of it), loads and runs in OMSimulator's command
    line, which gets nothing but the SSD's stop time and tolerance, without a warning (its check of
    the SSD against the standard's XSD among them): the same outputs at the same
    stamps as our ordered run of the archive, to 1e-9 of each signal's range; with a sliding-mode
    observer, whose sign() may switch a step apart on the last bits of the time, each signal's RMS
    difference within 0.1% of its RMS."""
    need("omsimulator")
    s = shipped.scenario(name, measured)
    if fmi == 3 and any(inst.model == "AdaptiveTrackingController" for inst in s.instances.values()):
        pytest.skip(FMI3_ORDER)
    sc.apply_overrides(s, stop_time=min(SHIPPED_STOP, s.stop_ns / NS))
    archive = ssp_export.export(s, work / f"shipped-{name}-fmi{fmi}.ssp", fmi=fmi, version=version)
    results = engines.run("omsimulator", archive)
    assert results.status == "completed", results.message
    assert results.metadata["warnings"] == ""  # its XSD check among them
    log = engines.to_log(results, work / f"shipped-{name}-fmi{fmi}-oms.mcap", archive)
    ours = work / f"shipped-{name}-fmi{fmi}-ordered.mcap"
    run(ssp_import.load(archive), [McapRecorder(ours)])
    assert read_log(ours).status == "completed"
    diffs = max_rel(log, ours)
    record_property("max_rel", max(diffs.values()))
    assert set(diffs) == {f"{n.strip('/')}.{f}" for n, t in read_log(ours).topics.items() for f in t.fields}
    assert all(np.array_equal(read_log(log).topics[t].times_ns, d.times_ns) for t, d in read_log(ours).topics.items())
    if any((inst.model or "").startswith("SMObserver") for inst in s.instances.values()):
        rms = _rms_rel(log, ours)
        record_property("rms_rel", max(rms.values()))
        assert max(rms.values()) <= 1e-3, max(rms.items(), key=lambda kv: kv[1])
    else:
        assert max(diffs.values()) <= 1e-9, max(diffs.items(), key=lambda kv: kv[1])


@pytest.mark.engines  # quick: a tenth of a second
def test_omsimulators_schema_check_is_active(work):
    """What makes the no-warning check above mean something: an SSD attribute the standard's XSD
    does not declare gets OMSimulator's schema warning (the run goes on)."""
    import zipfile

    need("omsimulator")
    s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    sc.apply_overrides(s, stop_time=0.1)
    good = ssp_export.export(s, work / "t1-schema.ssp")
    bad = work / "t1-schema-bad.ssp"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            dst.writestr(name, data.replace(b'<ssd:Component name="plant"', b'<ssd:Component bogus="1" name="plant"'))
    assert engines.run("omsimulator", good).metadata["warnings"] == ""
    warned = engines.run("omsimulator", bad)
    assert warned.status == "completed"
    assert "attribute 'bogus' is not declared for element 'Component'" in warned.metadata["warnings"]
    assert "does not conform to the SSP standard schema" in warned.metadata["warnings"]


@pytest.mark.engines  # quick: two runs of a tenth of a second
def test_omsimulator_runners_leave_no_temporary_files(work, tmp_path, monkeypatch):
    """Its Python API's SSP class makes a temporary folder of its own and leaves it: the runner
    gives it ours (TMPDIR), removed with everything else."""
    import tempfile

    for engine in OMS:
        need(engine)
    s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    sc.apply_overrides(s, stop_time=0.1)
    archive = ssp_export.export(s, work / "t1-temp.ssp")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.setenv("TMPDIR", str(scratch))
    for engine in OMS:
        assert engines.run(engine, archive).status == "completed"
        assert list(scratch.iterdir()) == [], engine


def _mismatched(work: Path) -> Path:
    """T1 with the plant's speed as the observer's angle, deliberately (units = "ignore")."""
    s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    sc.apply_overrides(s, stop_time=1.0)
    c = next(c for c in s.connections if c.target == ("observer", "y"))
    c.source, c.units = ("plant", "x2"), "ignore"
    return ssp_export.export(s, work / "t1-mismatched.ssp")


@pytest.mark.engines  # quick: a one-second run and a refusal
def test_omsimulator_checks_units_where_it_reads_them(work, record_property):
    """Its command line takes the connectors' units from the SSD (the deliberate connection's input
    carries none) and runs it as our master does; its Python API reads them from the FMUs and
    refuses the connection."""
    for engine in OMS:
        need(engine)
    archive = _mismatched(work)
    cli = engines.run("omsimulator", archive)
    assert cli.status == "completed", cli.message
    s = ssp_import.load(archive)
    run(s, [McapRecorder(work / "t1-mismatched.mcap")])
    log = engines.to_log(cli, work / "t1-mismatched-oms.mcap", archive)
    assert max(max_rel(log, work / "t1-mismatched.mcap").values()) <= 1e-9
    api = engines.run("omsimulator-api", archive)
    record_property("engine_message", api.message)
    assert api.status == "error" and "Unit mismatch in connection: plant.x2 -> observer.y" in api.message


BUILD_WITH_OMSIMULATOR = """
import sys, tomllib
from OMSimulator import SSP, CRef

fmus, scenario, out = sys.argv[1:]
s = tomllib.load(open(scenario, "rb"))
ssp = SSP()
for name, inst in s["instances"].items():
    ssp.addResource(f"{fmus}/{inst['model']}.fmu", new_name=f"resources/{inst['model']}.fmu")
    ssp.addComponent(CRef("default", name), f"resources/{inst['model']}.fmu")
    for key, value in inst.get("parameters", {}).items():
        ssp.setValue(CRef("default", name, key), value)
for text in s["connections"]:
    a, b = (part.strip().split(".") for part in text.split("->"))
    ssp.addConnection(CRef("default", *a), CRef("default", *b))
ssp.activeVariant.stopTime = s["stop_time"]
ssp.export(out)
"""


@pytest.mark.slow
@pytest.mark.engines
@pytest.mark.parametrize("name", ["t1-sine-ii", "t2-tracking-ii"])
def test_omsimulators_ssp_of_our_fmus_runs_in_our_master_as_the_scenario(work, name, record_property):
    """OMSimulator's Python API builds the scenario's system from our FMI 2.0 FMUs and exports it
    (SSP 2.0, its own layout: inline bindings, ssc:Enumeration connectors, no step): our master runs
    it bit for bit as the TOML scenario. Its own command line refuses that SSP (no
    oms:SimulationInformation); exported again by us, it runs there."""
    need("omsimulator-api")
    from orchestrator.interop.engines import omsimulator

    theirs = work / f"{name}-by-omsimulator.ssp"
    library = str(omsimulator._library())
    proc = subprocess.run(
        [sys.executable, "-c", BUILD_WITH_OMSIMULATOR, ROOT / "fmus" / "fmi2", SCENARIO_DIR / f"{name}.toml", theirs],
        capture_output=True,
        text=True,
        cwd=work,
        env={**os.environ, "PYTHONPATH": library, "LD_LIBRARY_PATH": library, "TMPDIR": str(work)},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    imported = ssp_import.load(theirs)
    assert imported.coupling == "ordered" and imported.step_ns == 1_000_000
    toml = sc.load(SCENARIO_DIR / f"{name}.toml")
    a, b = work / f"{name}-toml.mcap", work / f"{name}-their-ssp.mcap"
    run(toml, [McapRecorder(a)])
    run(imported, [McapRecorder(b)])
    la, lb = read_log(a), read_log(b)
    assert la.topics.keys() == lb.topics.keys()
    for topic, data in la.topics.items():
        for var, values in data.fields.items():
            assert np.array_equal(values, lb.topics[topic][var]), (topic, var)
    refused = engines.run("omsimulator", theirs)
    record_property("engine_message", refused.message)
    assert refused.status == "error" and "[NewSystem] internal error" in refused.message
    again = ssp_export.export(imported, work / f"{name}-again.ssp")
    assert engines.run("omsimulator", again, stop_time=1.0).status == "completed"


def _as_indices(archive: Path, out: Path) -> Path:
    """The archive with every FMI 3.0 output's ``dependencies`` (value references) rewritten as
    FMI 2.0 would give them: 1-based indices into the variables (ours: value reference + 1)."""
    import re
    import zipfile

    def shift(fmu: bytes) -> bytes:
        with zipfile.ZipFile(io.BytesIO(fmu)) as z:
            members = {n: z.read(n) for n in z.namelist()}
        md = members["modelDescription.xml"].decode()
        members["modelDescription.xml"] = re.sub(
            r'(<Output valueReference="\d+" dependencies=")([^"]*)"',
            lambda m: m.group(1) + " ".join(str(int(v) + 1) for v in m.group(2).split()) + '"',
            md,
        ).encode()
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in members.items():
                z.writestr(name, data)
        return buffer.getvalue()

    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():
            data = src.read(name)
            dst.writestr(name, shift(data) if name.endswith(".fmu") else data)
    return out


@pytest.mark.slow
@pytest.mark.engines
def test_omsimulator_reads_fmi3_dependencies_as_indices(work, record_property):
    """OMSimulator 3.0 reads an FMI 3.0 output's ``dependencies`` (value references, FMI 3.0
    section 2.4.8) as FMI 2.0's 1-based indices (ComponentFMU3CS.cpp: ``allVariables[index - 1]``),
    so it feeds T2's loop through in a wrong order: the reference agrees, the loop does not (the
    observer's estimates reach the controller before the new angle reaches the observer). With the
    dependencies rewritten as indices the same FMUs agree with our ordered run to 1e-9 up to 2 s."""
    need("omsimulator")
    s = sc.load(SCENARIO_DIR / f"{T2}.toml")
    sc.apply_overrides(s, stop_time=2.0)
    archive = ssp_export.export(s, work / "t2-2s-fmi3.ssp", fmi=3)
    ours = work / "t2-2s-fmi3-ordered.mcap"
    run(ssp_import.load(archive), [McapRecorder(ours)])
    wrong = max_rel(engines.to_log(engines.run("omsimulator", archive), work / "t2-oms3.mcap", archive), ours)
    record_property("max_rel", max(wrong.values()))
    assert max(wrong[f"reference.{v}"] for v in ("xd", "xd_dot", "xd_ddot")) <= 1e-9
    assert wrong["controller.u"] > 1e-3 and wrong["observer.x2_hat"] > 1e-3
    fixed = _as_indices(archive, work / "t2-2s-fmi3-indices.ssp")
    right = max_rel(engines.to_log(engines.run("omsimulator", fixed), work / "t2-oms3-indices.mcap", fixed), ours)
    assert max(right.values()) <= 1e-9, max(right.items(), key=lambda kv: kv[1])
