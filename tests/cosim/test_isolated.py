"""Isolated instances (``process = "isolated"``): the FMU in a child process, real FMUs throughout.

Expectations: an isolated instance gives the same bits as the same FMU in process (our FMUs in a
shipped scenario, the Reference FMUs with their events, stop requests and every FMI 3.0 type);
``crash_fmu.c`` (compiled here) crashing, calling exit(), aborting or hanging in its child ends
the run as an error at the step it chose, with one line naming the instance and how its process
ended, every sample before kept in a finished log, and the strict FMU in process beside it
terminated and freed (it notes how in $STRICT_FMU_FREED).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from benchmarks.reference_fmus import REFERENCE_DIR, STOP_TIMES, fmu_path, scenario
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.cosim.slaves.isolated import IsolatedSlave
from orchestrator.cosim.status import RunStatus
from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.support import strict_fmu

CRASH_SOURCE = Path(__file__).parents[1] / "support" / "crash_fmu.c"
MODES = {"segfault": 1, "exit": 2, "hang": 3, "abort": 4, "error": 5}
_CRASH_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Crash" guid="{crash-fmu}" generationTool="frictwin tests"
  numberOfEventIndicators="0" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="crash" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="calculated">
      <Real/></ScalarVariable>
    <ScalarVariable name="u" valueReference="1" causality="input" variability="continuous"><Real start="0"/>
      </ScalarVariable>
    <ScalarVariable name="at" valueReference="2" causality="parameter" variability="fixed"><Real start="0"/>
      </ScalarVariable>
    <ScalarVariable name="mode" valueReference="0" causality="parameter" variability="fixed">
      <Integer start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="1" causality="output" variability="discrete" initial="exact">
      <Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies="2"/><Unknown index="5" dependencies=""/></Outputs>
    <InitialUnknowns><Unknown index="1" dependencies="2"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """The crash FMU and the strict FMU, compiled once."""
    folder = tmp_path_factory.mktemp("isolated-fmus")
    library = folder / "crash.so"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        ["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-I", str(include), "-o", str(library), str(CRASH_SOURCE)],
        check=True,
        capture_output=True,
    )
    crash = folder / "crash.fmu"
    with zipfile.ZipFile(crash, "w") as zf:
        zf.writestr("modelDescription.xml", _CRASH_MD)
        zf.write(library, "binaries/linux64/crash.so")
    return {"crash": crash, "strict": strict_fmu.build(folder)}


class Rows(Observer):
    """Every sample of a run, and how it ended."""

    def begin(self, info) -> None:
        self.blocks, self.columns = [], info.columns

    def samples(self, times_ns, values) -> None:
        self.blocks.append(np.array(values))

    def end(self, result) -> None:
        self.rows = np.concatenate(self.blocks) if self.blocks else np.empty((0, 0))


def _run(text: str, step_timeout: float | None = None):
    rows = Rows()
    result = run(sc.from_dict(tomllib.loads(text)), [rows], step_timeout=step_timeout)
    return result, rows


def _isolated(text: str, instance: str) -> str:
    return text.replace(f"[instances.{instance}]\n", f'[instances.{instance}]\nprocess = "isolated"\n', 1)


def _crash_scenario(fmus: dict[str, Path], mode: str, at: float = 0.5, stop: float = 1.0) -> str:
    return f"""
stop_time = {stop}
step = 0.01
connections = ["strict.x -> crash.u", "crash.y -> strict.u"]
[instances.crash]
fmu = "{fmus["crash"]}"
process = "isolated"
parameters = {{ mode = {MODES[mode]}, at = {at} }}
[instances.strict]
fmu = "{fmus["strict"]}"
"""


def test_a_shipped_scenario_gives_the_same_bits_with_its_plant_isolated(caplog):
    text = (SCENARIO_DIR / "t2-tracking-ii.toml").read_text().replace("stop_time = 60.0", "stop_time = 2.0")
    assert "stop_time = 2.0" in text
    ours = _run(text)
    with caplog.at_level(logging.DEBUG, logger="orchestrator.cosim.run.loop"):
        theirs = _run(_isolated(text, "plant"))
    assert "stepping: python (instance 'plant' runs in its own process (isolated))" in caplog.messages
    assert ours[0].status == theirs[0].status == RunStatus.COMPLETED, theirs[0].message
    assert ours[1].rows.shape == theirs[1].rows.shape == (2001, ours[1].rows.shape[1])
    assert np.array_equal(ours[1].rows.view(np.uint64), theirs[1].rows.view(np.uint64))


@pytest.mark.parametrize("mode", ["segfault", "exit", "abort", "hang"])
def test_a_child_that_dies_or_hangs_fails_the_run_and_keeps_the_rest(fmus, mode, tmp_path, monkeypatch):
    freed = tmp_path / "freed.txt"
    monkeypatch.setenv("STRICT_FMU_FREED", str(freed))
    result, rows = _run(_crash_scenario(fmus, mode), step_timeout=1.0 if mode == "hang" else None)
    how = {
        "segfault": "died of SIGSEGV",
        "exit": "ended with exit(3)",
        "abort": "died of SIGABRT",
        "hang": "did not answer within 0.8 s (hung) and was killed",
    }[mode]
    assert result.status == RunStatus.ERROR
    assert result.message == f"instance 'crash' (Crash): doStep failed at t=0.5 s: its isolated process {how}"
    assert "\n" not in result.message
    # the exchange at t = 0, 0.01, ..., 0.5 was recorded before the step from 0.5 failed
    assert rows.rows.shape[0] == 51
    n = dict(rows.columns["crash"])["n"]
    assert rows.rows[:, n].tolist() == list(range(51))  # the Integer output, through the typed path
    assert freed.read_text() == "terminated\n"  # the strict FMU in process ended as the state machine wants


def test_an_error_the_fmu_reports_in_its_child_names_its_message(fmus):
    result, rows = _run(_crash_scenario(fmus, "error", at=0.2))
    assert result.status == RunStatus.ERROR
    assert result.message == "instance 'crash' (Crash): doStep failed at t=0.2 s: crash FMU: failing as asked"
    assert rows.rows.shape[0] == 21


def test_the_command_line_fails_with_one_line_and_a_finished_log(fmus, tmp_path):
    path, log = tmp_path / "crash.toml", tmp_path / "crash.mcap"
    path.write_text(_crash_scenario(fmus, "segfault", at=0.25))
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(log)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=60,
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    failed = [line for line in proc.stderr.splitlines() if "its isolated process died of SIGSEGV" in line]
    assert len(failed) == 1 and "instance 'crash' (Crash)" in failed[0], proc.stderr
    from mcap.reader import make_reader

    with open(log, "rb") as f:  # finished: the summary is there
        summary = make_reader(f, validate_crcs=True).get_summary()
    topic = {c.id: c.topic for c in summary.channels.values()}
    counts = {topic[k]: v for k, v in summary.statistics.channel_message_counts.items()}
    assert counts["/crash"] == counts["/strict"] == 26


@pytest.mark.parametrize("bad", ['"elsewhere"', "true"])
def test_a_bad_process_field_is_one_line(bad):
    text = f'[instances.p]\nmodel = "Pendulum"\nprocess = {bad}\n'
    with pytest.raises(Exception, match=r"^instances\.p\.process: expected one of in-process, isolated, got"):
        sc.from_dict(tomllib.loads(text))
    python = '[instances.p]\nmodel = "Pendulum"\nimplementation = "python"\nprocess = "isolated"\n'
    with pytest.raises(Exception, match=r"^instances\.p\.process: the Python implementation runs in process only"):
        sc.from_dict(tomllib.loads(python))


def test_an_fmu_that_cannot_be_opened_is_refused_from_its_child(tmp_path):
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"not a zip")
    text = f'[instances.p]\nfmu = "{bad}"\nprocess = "isolated"\n'
    with pytest.raises(Exception, match=r"^scenario: instances\.p\.fmu: ") as info:
        run(sc.from_dict(tomllib.loads(text)))
    assert type(info.value).__name__ == "UserError" and "\n" not in str(info.value)


CS, ME = "co-simulation", "model-exchange"
REFERENCE = [("BouncingBall", 3, CS), ("Stair", 2, CS), ("Stair", 3, CS), ("Feedthrough", 3, CS)]
REFERENCE += [("Dahlquist", 2, CS), ("VanDerPol", 2, ME)]


@pytest.mark.skipif(not REFERENCE_DIR.exists(), reason=f"the Reference FMUs are not at {REFERENCE_DIR}")
@pytest.mark.parametrize(("model", "fmi", "interface"), REFERENCE, ids=[f"{m}-fmi{v}-{i}" for m, v, i in REFERENCE])
def test_reference_fmus_isolated_give_the_same_bits(model, fmi, interface):
    stop = STOP_TIMES[model] if model == "Stair" else 1.0  # Stair asks to stop at 9 s
    text = scenario(fmu_path(model, fmi), stop, interface=interface)
    ours, theirs = _run(text), _run(_isolated(text, "m"))
    assert (ours[0].status, ours[0].message) == (theirs[0].status, theirs[0].message)
    assert ours[0].status == (RunStatus.TERMINATED if model == "Stair" else RunStatus.COMPLETED)
    assert ours[1].rows.shape == theirs[1].rows.shape and ours[1].rows.shape[0] > 1
    assert np.array_equal(ours[1].rows.view(np.uint64), theirs[1].rows.view(np.uint64))


def test_the_isolated_slave_says_where_it_runs_and_frees_its_child(fmus):
    slave = IsolatedSlave("crash", fmus["crash"], "test")
    proc = slave._proc
    assert slave.describe()["process"] == "isolated" and slave.model == "Crash"
    assert set(slave.variables) == {"y", "u", "at", "mode", "n"}
    slave.close()
    assert proc.poll() == 0


@pytest.mark.slow
def test_the_whole_t2_run_with_its_plant_isolated_gives_the_same_log_and_metrics(tmp_path):
    from mcap.reader import make_reader

    from orchestrator.logs.reader import read_log
    from orchestrator.studies import metrics

    source = SCENARIO_DIR / "t2-tracking-ii.toml"
    isolated = tmp_path / "t2-tracking-ii.toml"
    isolated.write_text(_isolated(source.read_text(), "plant"))
    messages, values = [], []
    for path, log in ((source, tmp_path / "in.mcap"), (isolated, tmp_path / "iso.mcap")):
        proc = subprocess.run(
            [sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(log)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr
        with open(log, "rb") as f:
            reader = make_reader(f)
            topics = {c.id: c.topic for c in reader.get_summary().channels.values()}
            messages.append([(topics[m.channel_id], m.log_time, m.data) for _, _, m in reader.iter_messages()])
        values.append(metrics.compute(metrics.signals(read_log(log)), (0.0, 60.0), 1.0))
    assert len(messages[0]) == 5 * 60001 and messages[0] == messages[1]
    assert values[0].keys() == values[1].keys()
    for key, value in values[0].items():
        assert np.array_equal(np.asarray(value), np.asarray(values[1][key])), key


def test_a_session_resets_its_isolated_child_and_runs_the_same_again(fmus):
    from orchestrator.cosim.run.reuse import Session

    scenario = sc.from_dict(tomllib.loads(_crash_scenario(fmus, "segfault", at=5.0, stop=0.3)))
    with Session() as session:
        outcomes = []
        for _ in range(2):
            rows = Rows()
            result = run(scenario, [rows], session=session)
            outcomes.append((result.status, rows.rows))
            (kept,) = [s for s in session._kept.values() if isinstance(s, IsolatedSlave)]
            outcomes.append(kept._proc.pid)  # the second run's child is the first's, reset
    assert outcomes[1] == outcomes[3] and session.reused == 2
    assert outcomes[0][0] == outcomes[2][0] == RunStatus.COMPLETED
    assert np.array_equal(outcomes[0][1], outcomes[2][1]) and outcomes[0][1].shape[0] == 31


def test_ctrl_c_to_the_process_group_interrupts_the_run_not_the_child(fmus, tmp_path):
    import signal
    import time

    path, log = tmp_path / "long.toml", tmp_path / "long.mcap"
    path.write_text(_crash_scenario(fmus, "segfault", at=1e6, stop=1e5))
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        start_new_session=True,  # a process group of its own, as a shell gives a command
    )
    deadline = time.monotonic() + 60
    while not log.with_name(log.name + ".part").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "isolated process" not in err
