"""``frictwin check FMU`` (issue 23): the report of what an FMU is, then a run of it alone per
interface, one outcome line each; exit 0 only if every run ran, 1 if one did not, 2 for bad input.

Expectations come from the FMUs themselves, read here with lxml (variables by type and causality,
outputs, the default experiment), not from frictwin's reading: our FMUs, the Reference FMUs, the
hostile FMUs of ``tests/support/run_fmus.py`` (a crash must end the child run only, named in one line),
an FMU whose modelDescription fails the schema and a source-only FMU (compiled once)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from lxml import etree

from orchestrator.paths import FMU_DIR, ROOT
from tests.cosim.test_compile_sources import repacked
from tests.cosim.test_importer_types import crafted
from tests.support.run_fmus import session_fmus

REFERENCE = ROOT.parent / "shared" / "reference-fmus"
OURS = sorted((FMU_DIR / "fmi2").glob("*.fmu")) + sorted((FMU_DIR / "fmi3").glob("*.fmu"))


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmu-cache")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return session_fmus(tmp_path_factory)


def check(*args, cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "FRICTWIN_CACHE": str(cache)}
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", "check", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )


def parsed(stdout: str) -> tuple[dict[str, str], list[str]]:
    """The report's rows (label -> value, continuation rows joined) and the outcome lines."""
    rows: dict[str, str] = {}
    outcomes, label = [], None
    for line in stdout.splitlines():
        if re.match(r"(co-simulation|model-exchange|scheduled-execution|not run): ", line):
            outcomes.append(line)
        elif line.startswith(" "):
            rows[label] += "\n" + line.strip()
        else:
            label, value = line[:21].strip(), line[21:]
            rows[label] = value
    return rows, outcomes


def declared(fmu: Path) -> dict:
    """What the modelDescription says, read with lxml: variables by (type, causality), outputs, interfaces,
    the default experiment."""
    with zipfile.ZipFile(fmu) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    counts: dict[tuple[str, str], int] = {}
    for v in root.find("ModelVariables"):
        if not isinstance(v.tag, str):
            continue
        kind = v.tag if v.tag != "ScalarVariable" else next(c.tag for c in v if isinstance(c.tag, str))
        key = (kind, v.get("causality", "local"))
        counts[key] = counts.get(key, 0) + 1
    de = root.find("DefaultExperiment")
    return {
        "counts": counts,
        "outputs": sum(n for (_, c), n in counts.items() if c == "output"),
        "interfaces": [
            n
            for tag, n in (("CoSimulation", "co-simulation"), ("ModelExchange", "model-exchange"))
            if root.find(tag) is not None
        ],
        "stop": float(de.get("stopTime")) if de is not None and de.get("stopTime") else 1.0,
        "step": float(de.get("stepSize")) if de is not None and de.get("stepSize") else 1e-3,
        "version": root.get("fmiVersion"),
        "guid": root.get("guid") or root.get("instantiationToken"),
    }


def assert_variables(rows: dict[str, str], fmu: Path) -> None:
    table = rows["variables"].splitlines()
    columns = table[0].split()[1:]
    seen = {}
    for line in table[1:]:
        if line.startswith("and "):  # FMI 3.0 aliases: not variables of their own
            continue
        kind, *cells = line.split()
        seen.update({(kind, c): int(n) for c, n in zip(columns[:-1], cells[:-1], strict=True) if int(n)})
    assert seen == declared(fmu)["counts"]


def assert_ran(outcome: str, interface: str, start: str, stop: str, steps: int, outputs: int) -> None:
    expected = rf"{interface}: ran {start}\.\.{stop} s in {steps:,} steps \(\d+\.\d\d s\); {outputs} outputs? finite"
    assert re.fullmatch(expected, outcome), (expected, outcome)


def test_our_fmu_reports_what_it_is_and_runs(cache):
    fmu = FMU_DIR / "fmi2" / "Pendulum.fmu"
    done = check(fmu, "--stop-time", "2", cache=cache)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    rows, outcomes = parsed(done.stdout)
    md = declared(fmu)
    assert rows["FMU"] == str(fmu) and rows["FMI version"] == "2.0" and rows["GUID"] == md["guid"]
    assert rows["co-simulation"].startswith("Pendulum: canHandleVariableCommunicationStepSize, canGetAndSetFMUstate")
    assert rows["this platform"] == "linux64: binaries/linux64/Pendulum.so in the FMU"
    assert rows["model-exchange"].startswith("Pendulum: canGetAndSetFMUstate, canSerializeFMUstate")
    assert rows["sources"] == "8 files, 6 listed to compile" and rows["FMI schema"] == "valid"
    assert rows["not supported"] == "nothing" and rows["default experiment"].startswith("start 0.0, stop 10.0")
    assert_variables(rows, fmu)
    assert rows["run"] == "0..2 s at 0.001 s: 2,000 steps (--stop-time; the default experiment's step)"
    assert len(outcomes) == 2
    for outcome, interface in zip(outcomes, ["co-simulation", "model-exchange"], strict=True):
        assert_ran(outcome, interface, "0", "2", 2000, 3)  # x1, x2, u_applied


def test_a_reference_fmu_runs_both_interfaces_for_its_default_experiment(cache):
    fmu = REFERENCE / "fmi3" / "BouncingBall.fmu"
    if not fmu.exists():
        pytest.skip(f"the Reference FMUs are not at {REFERENCE}")
    done = check(fmu, cache=cache)
    assert done.returncode == 0, done.stdout + done.stderr
    rows, outcomes = parsed(done.stdout)
    md = declared(fmu)
    assert rows["instantiation token"] == md["guid"] and rows["FMI version"] == "3.0"
    assert "numberOfEventIndicators=1" in rows["model-exchange"] and "hasEventMode" in rows["co-simulation"]
    assert_variables(rows, fmu)
    assert [o.split(":")[0] for o in outcomes] == md["interfaces"] == ["co-simulation", "model-exchange"]
    for outcome, interface in zip(outcomes, md["interfaces"], strict=True):
        assert_ran(outcome, interface, "0", "3", round(md["stop"] / md["step"]), md["outputs"])
    one = check(fmu, "--interface", "model-exchange", "--stop-time", "1", "--step", "0.1", cache=cache)
    assert one.returncode == 0 and parsed(one.stdout)[1] == [parsed(one.stdout)[1][0]], one.stdout
    assert_ran(parsed(one.stdout)[1][0], "model-exchange", "0", "1", 10, md["outputs"])


def test_a_clock_without_a_driver_is_refused_in_the_line_of_the_master(cache):
    """The Reference FMU Clocks (Scheduled Execution) has a triggered input clock: alone, nothing
    drives it, and the run is refused in the master's one line (with a driver it runs:
    tests/cosim/test_clocks.py)."""
    fmu = REFERENCE / "fmi3" / "Clocks.fmu"
    if not fmu.exists():
        pytest.skip(f"the Reference FMUs are not at {REFERENCE}")
    done = check(fmu, cache=cache)
    rows, outcomes = parsed(done.stdout)
    line = "input clock 'inClock2' (input clock, intervalVariability=\"triggered\") has no driver"
    assert done.returncode == 1 and len(outcomes) == 1, done.stdout
    assert outcomes[0].startswith("scheduled-execution: not run: ") and line in outcomes[0], done.stdout
    assert rows["scheduled-execution"] == "Clocks: no optional capabilities"


@pytest.mark.parametrize(
    "kind,fmi,outcome",
    [
        ("segfault", 2, "crashed: SIGSEGV in fmi2DoStep at t=1.5 s"),
        ("segfault", 3, "crashed: SIGSEGV in fmi3DoStep at t=1.5 s"),
        ("abort", 2, "crashed: SIGABRT in fmi2DoStep at t=1.5 s"),
        ("exit", 2, "error: instance 'Sensor' (Sensor): fmi2DoStep in the step from t=1.5 s called exit(3)"),
    ],
)
def test_a_crashing_fmu_ends_its_run_only_and_is_named(cache, fmus, kind, fmi, outcome):
    done = check(fmus[kind, fmi], "--stop-time", "3", cache=cache)
    assert done.returncode == 1, done.stdout + done.stderr  # not killed by the signal: the child was
    rows, outcomes = parsed(done.stdout)
    assert rows["FMI version"] == f"{fmi}.0" and outcomes == [f"co-simulation: {outcome}"], done.stdout
    assert "Traceback" not in done.stderr


def test_an_invalid_model_description_is_reported_and_runs_with_no_validate(cache, tmp_path):
    old = 'variability="tunable" initial="exact" canHandleMultipleSetPerTimeInstant="true">\n      <Integer'
    fmu = crafted(FMU_DIR / "fmi2" / "Sensor.fmu", tmp_path, "bad.fmu", [(old, old.replace('"true"', '"yes"'))])
    done = check(fmu, "--stop-time", "1", cache=cache)
    rows, outcomes = parsed(done.stdout)
    assert done.returncode == 1, done.stdout + done.stderr
    assert rows["FMI schema"].startswith("fails: variable 'seed' (Integer): ERROR (line 25")
    assert "'yes' is not a valid value of the atomic type 'xs:boolean'" in rows["FMI schema"].replace("\n", " ")
    assert outcomes == [
        "co-simulation: not run: its modelDescription.xml fails the FMI schema (see above); "
        "--no-validate runs it anyway"
    ]
    anyway = check(fmu, "--stop-time", "1", "--no-validate", cache=cache)
    assert anyway.returncode == 0, anyway.stdout + anyway.stderr
    assert_ran(parsed(anyway.stdout)[1][0], "co-simulation", "0", "1", 1000, 1)


def test_a_source_only_fmu_is_compiled_once_then_reused(tmp_path):
    fmu = repacked(FMU_DIR / "fmi3" / "Sensor.fmu", tmp_path / "Sensor.fmu")
    refused = check(fmu, "--stop-time", "1", "--no-compile", cache=tmp_path / "cache")
    rows, outcomes = parsed(refused.stdout)
    lacking = (
        f"{fmu} has no binary for x86_64-linux (no binaries/x86_64-linux/Sensor.so; it has no binaries); it "
        f"has sources for this platform, which --no-compile forbids compiling"
    )
    assert refused.returncode == 1 and outcomes == [f"co-simulation: not run: {lacking}"], refused.stdout
    assert rows["binaries"] == "none" and rows["this platform"].startswith("no binary for x86_64-linux")
    first = check(fmu, "--stop-time", "1", cache=tmp_path / "cache")
    assert first.returncode == 0, first.stdout + first.stderr
    assert first.stderr.count("compiled from its sources into the FMU cache") == 1, first.stderr
    rows, outcomes = parsed(first.stdout)
    assert rows["this platform"].startswith("x86_64-linux: compiled from its sources into the FMU cache")
    assert_ran(outcomes[0], "co-simulation", "0", "1", 1000, 1)
    again = check(fmu, "--stop-time", "1", cache=tmp_path / "cache")
    assert again.returncode == 0 and again.stderr == "" and parsed(again.stdout)[0] == rows, again.stderr


@pytest.mark.parametrize(
    "args,message",
    [
        (["nowhere.fmu"], "nowhere.fmu does not exist"),
        ([FMU_DIR / "fmi2" / "Sensor.fmu", "--interface", "model-exchange"], "--interface model-exchange: "),
        ([FMU_DIR / "fmi2" / "Pendulum.fmu", "--step", "0.003"], "--step: 0.003 s must be positive and divide the run"),
        ([FMU_DIR / "fmi2" / "Pendulum.fmu", "--stop-time", "-1"], "--stop-time: -1 s is not after the start time 0 s"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cache, args, message):
    done = check(*args, cache=cache)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and done.stdout == "" and len(lines) == 1 and message in lines[0], done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("fmu", OURS, ids=lambda p: f"fmi{p.parent.name[-1]}-{p.stem}")
def test_every_fmu_of_ours_checks(cache, fmu):
    done = check(fmu, cache=cache)
    assert done.returncode == 0 and done.stderr == "", done.stdout + done.stderr
    md = declared(fmu)
    outcomes = parsed(done.stdout)[1]
    assert [o.split(":")[0] for o in outcomes] == md["interfaces"]
    for outcome, interface in zip(outcomes, md["interfaces"], strict=True):
        assert_ran(outcome, interface, "0", f"{md['stop']:g}", round(md["stop"] / md["step"]), md["outputs"])


REFERENCE_FMUS = sorted(REFERENCE.glob("fmi*/*.fmu"))


@pytest.mark.slow
@pytest.mark.skipif(not REFERENCE_FMUS, reason=f"the Reference FMUs are not at {REFERENCE}")
@pytest.mark.parametrize("fmu", REFERENCE_FMUS, ids=lambda p: f"{p.parent.name}-{p.stem}")
def test_every_reference_fmu_checks(cache, fmu):
    """Each runs both interfaces for its default experiment but Clocks (its triggered clock has no
    driver alone: exit 1) and Roberts, whose 1e8 s lie beyond the time base: refused in one line,
    run with --stop-time."""
    done = check(fmu, cache=cache)
    outcomes = parsed(done.stdout)[1]
    if fmu.stem == "Clocks":
        assert done.returncode == 1 and len(outcomes) == 1 and "'inClock2'" in outcomes[0], done.stdout
        return
    if fmu.stem == "Roberts":
        assert done.returncode == 1 and all(
            "beyond the 9,007,199 s" in o and o.endswith("--stop-time T runs it") for o in outcomes
        ), done.stdout
        done = check(fmu, "--stop-time", "10", cache=cache)
        outcomes = parsed(done.stdout)[1]
    assert done.returncode == 0, done.stdout + done.stderr
    md = declared(fmu)
    assert [o.split(":")[0] for o in outcomes] == md["interfaces"] == ["co-simulation", "model-exchange"]
    for outcome in outcomes:
        assert re.search(r": ran [\d.]+\.\.[\d.]+ s in [\d,]+ steps \(\d+\.\d\d s\)", outcome), outcome
