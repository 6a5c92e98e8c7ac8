"""Saved runs: a run saved at t and continued equals the uninterrupted run bit for bit.

The reference is always one uninterrupted run of the same scenario; the continued run's log
starts at the state's time (that point repeated) and must equal the reference from there: every
message's bytes on every topic (read with the mcap library alone), the samples the master hands
over, the study metrics over the continued span. Cases: T2 through the command line, the kernel
and the Python loop in every combination, FMI 3.0, Python implementations, Jacobi coupling, noise
on a connection and inside the sensor FMU, an input table, the Reference FMUs, waiting live
changes, a run killed by SIGKILL and restarted from its last state; then the refusals, and the
forks of ``cosim.run.fork``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator.cosim.run import kernel, master
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run import state as st
from orchestrator.cosim.run.fork import start
from orchestrator.cosim.run.observers import Observer
from orchestrator.cosim.supervision.controls import RunControls
from orchestrator.errors import UserError
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.logs.reader import read_log
from orchestrator.paths import ROOT, SCENARIO_DIR
from orchestrator.studies import metrics

REF = ROOT.parent / "shared" / "reference-fmus"
CORPUS = ROOT.parent / "shared" / "third-party-fmus"
T2 = SCENARIO_DIR / "t2-tracking-ii.toml"


class Capture(Observer):
    """Every sample and change of a run, as the master hands them over."""

    def __init__(self) -> None:
        self.times, self.rows, self.changes = [], [], []

    def samples(self, times_ns, values) -> None:
        self.times.append(times_ns.copy())
        self.rows.append(values.copy())

    def changed(self, change) -> None:
        self.changes.append(change)

    def end(self, result) -> None:
        self.result = result

    def after(self, t_ns: int) -> tuple[bytes, bytes]:
        """The sample times and rows from ``t_ns`` on, as bytes."""
        times, rows = np.concatenate(self.times), np.concatenate(self.rows)
        keep = times >= t_ns
        return times[keep].tobytes(), rows[keep].tobytes()


def frictwin(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)], capture_output=True, text=True, cwd=ROOT, **kw
    )


def scenario(name: str = "t2-tracking-ii", stop: float = 10.0, fmi: int | None = None, python=(), jacobi=False):
    s = sc.load(SCENARIO_DIR / f"{name}.toml")
    sc.apply_overrides(s, stop_time=stop, coupling="jacobi" if jacobi else None)
    for inst in s.instances.values():
        if fmi is not None:
            inst.fmi_version = fmi
        if inst.name in python:
            inst.implementation = "python"
    return s


def messages(path: Path, from_ns: int = 0) -> dict[str, list[tuple[int, bytes]]]:
    """Every message of every topic from ``from_ns`` on: (log time, the message's bytes)."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if message.log_time >= from_ns:
                out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return out


def continued(make, t_save: float, tmp_path: Path, save_kernel=True, run_kernel=True, **options):
    """(reference capture, continued capture, state): ``make(stop)`` saved at ``t_save`` and continued
    to the reference's stop time."""
    ref = Capture()
    assert master.run(make(None), [ref]).completed
    path = tmp_path / "run.state"
    was = kernel.ENABLED[0]
    try:
        kernel.ENABLED[0] = save_kernel
        assert master.run(make(t_save), [Capture()], save_state=path).completed
        kernel.ENABLED[0] = run_kernel
        cont = Capture()
        result = master.run(make(None), [cont], from_state=path, **options)
    finally:
        kernel.ENABLED[0] = was
    assert result.completed, result.message
    return ref, cont, st.read(path)


def assert_equal_from(ref: Capture, cont: Capture, t_ns: int) -> None:
    assert np.concatenate(cont.times)[0] == t_ns  # the continued log starts at the state's time
    assert cont.after(t_ns) == ref.after(t_ns)


def from_5_s(log):
    """A log cut to its samples from 5 s on."""
    topics = {}
    for name, topic in log.topics.items():
        keep = topic.times_ns >= 5 * 10**9
        topics[name] = replace(
            topic, times_ns=topic.times_ns[keep], fields={k: v[keep] for k, v in topic.fields.items()}
        )
    return replace(log, topics=topics)


# -- bit for bit ---------------------------------------------------------------------------


def test_t2_saved_at_5_s_and_continued_to_10_s_equals_the_uninterrupted_10_s_run(tmp_path):
    full, first, second, saved = (tmp_path / n for n in ("full.mcap", "first.mcap", "second.mcap", "t2.state"))
    assert frictwin("run", T2, "--stop-time", 10, "-o", full).returncode == 0
    proc = frictwin("run", T2, "--stop-time", 5, "-o", first, "--save-state", saved)
    assert proc.returncode == 0 and f"state at t=5 s saved: {saved}" in proc.stderr, proc.stderr
    proc = frictwin("run", T2, "--stop-time", 10, "-o", second, "--from-state", saved)
    assert proc.returncode == 0, proc.stderr
    a, b = messages(full, 5 * 10**9), messages(second)
    assert set(a) == set(b) == {"/reference", "/plant", "/sensor", "/observer", "/controller"}
    for topic in a:
        assert len(b[topic]) == 5001 and b[topic] == a[topic], topic  # every message's bytes from 5 s on
    assert messages(first)["/plant"][-1] == b["/plant"][0]  # the state's point: the last of one, the first of the other
    logs = from_5_s(read_log(full)), read_log(second)  # the metrics of the span both runs cover
    got = [metrics.compute(metrics.signals(log), (0.0, math.inf), 2 * math.pi / 7) for log in logs]
    numbers = [{k: v for k, v in g.items() if isinstance(v, float)} for g in got]
    assert len(numbers[0]) > 10 and json.dumps(numbers[0]) == json.dumps(numbers[1])
    assert logs[1].run["from_state"] == str(saved) and logs[1].run["from_state_time"] == "5.0"


@pytest.mark.parametrize(
    "save_kernel, run_kernel, fmi, python, jacobi",
    [
        (True, True, 2, (), False),
        (True, False, 2, (), False),
        (False, True, 2, (), False),
        (False, False, 3, (), False),
        (True, True, 3, (), True),
        (True, True, 2, ("observer", "controller"), False),
        (False, False, 2, ("plant",), True),
    ],
)
def test_kernel_python_loop_fmi3_python_implementations_and_jacobi(
    tmp_path, save_kernel, run_kernel, fmi, python, jacobi
):
    def make(stop):  # T2 diverges under Jacobi coupling (docs/interop.md): T1 there
        name = "t1-sine-ii" if jacobi else "t2-tracking-ii"
        return scenario(name, stop=stop or 3.0, fmi=fmi, python=python, jacobi=jacobi)

    ref, cont, saved = continued(make, 1.5, tmp_path, save_kernel, run_kernel)
    assert saved.k == 1500
    assert_equal_from(ref, cont, 1_500_000_000)


def test_noise_on_a_connection_continues_from_its_position(tmp_path):
    def make(stop):
        s = scenario("t1-sine-ii", stop=stop or 4.0)
        s.seed = 7
        c = next(c for c in s.connections if c.source == ("plant", "x1"))
        c.noise_variance = 1e-4
        return s

    ref, cont, _ = continued(make, 2.5, tmp_path)
    assert_equal_from(ref, cont, 2_500_000_000)
    quiet = Capture()
    s = make(None)
    s.connections[1].noise_variance = 0.0
    master.run(s, [quiet])
    assert quiet.after(2_500_000_000) != ref.after(2_500_000_000)  # the noise is there


def test_the_sensor_fmu_s_own_noise_continues_too(tmp_path):
    def make(stop):
        return scenario("hydro-2-ii", stop=stop or 3.0)

    assert make(None).instances["sensor"].parameters.get("noise_variance", 0) > 0
    ref, cont, _ = continued(make, 1.0, tmp_path)
    assert_equal_from(ref, cont, 1_000_000_000)


def test_an_input_table_continues_at_its_row(tmp_path):
    csv = tmp_path / "u.csv"
    t = [k / 100 for k in range(301)]
    csv.write_text("time,u\n" + "".join(f"{a!r},{25 * math.sin(5 * a) + 3 * math.cos(17 * a)!r}\n" for a in t))

    def make(stop):
        s = scenario("t1-sine-ii", stop=stop or 3.0)
        s.instances["source"] = sc.Instance(name="source", table=csv)
        return s

    for run_kernel in (True, False):
        ref, cont, saved = continued(make, 1.25, tmp_path, run_kernel=run_kernel)
        assert_equal_from(ref, cont, 1_250_000_000)
    assert saved.manifest["instances"]["source"]["kind"] == "table"


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_reference_bouncing_ball_continues_bit_for_bit(tmp_path, fmi):
    if not REF.is_dir():
        pytest.skip(f"the FMI Reference FMUs are not at {REF}")

    def make(stop):
        return sc.from_dict(
            {
                "name": "ball",
                "stop_time": stop or 3.0,
                "step": 0.01,
                "instances": {"ball": {"fmu": str(REF / f"fmi{fmi}" / "BouncingBall.fmu")}},
            }
        )

    ref, cont, _ = continued(make, 1.3, tmp_path)
    assert_equal_from(ref, cont, 1_300_000_000)


class Ask(Observer):
    """Asks for ``controller.kp`` = 2000 in the batch that ends at ``t_ns`` (one point a batch)."""

    def __init__(self, controls: RunControls, t_ns: int) -> None:
        self.controls, self.t_ns = controls, t_ns

    def samples(self, times_ns, values) -> None:
        if times_ns[-1] == self.t_ns:
            self.controls.request("controller.kp", 2000.0)


def test_a_live_change_waiting_at_the_save_applies_at_the_next_point(tmp_path):
    """Asked for right after point 1000 (received during the step from it): in effect at 1001,
    in the uninterrupted run and in the one continued from the state saved at point 1000."""
    path = tmp_path / "live.state"
    runs = []
    for stop, options in ((2.0, {}), (1.0, {"save_state": path}), (2.0, {"from_state": path})):
        controls = RunControls()
        cap = Capture()
        observers = [cap] if "from_state" in options else [cap, Ask(controls, 10**9)]
        assert master.run(scenario(stop=stop), observers, controls=controls, batch_ns=10**6, **options).completed
        runs.append(cap)
    assert st.read(path).pending == [("controller.kp", 2000.0, 1000)]
    ref, cont = runs[0], runs[2]
    assert [(c.k, c.new) for c in ref.changes] == [(c.k, c.new) for c in cont.changes] == [(1001, 2000.0)]
    assert_equal_from(ref, cont, 10**9)


def test_parameters_the_continuation_sets_otherwise_change_at_the_state_s_time(tmp_path):
    path = tmp_path / "t2.state"
    master.run(scenario(stop=1.0), [], save_state=path)
    s = scenario(stop=2.0)
    s.instances["controller"].parameters["kp"] = 3200.0
    cap = Capture()
    assert master.run(s, [cap], from_state=path).completed
    assert [(c.name, c.old, c.new, c.t_ns) for c in cap.changes] == [("controller.kp", 1600.0, 3200.0, 10**9)]
    ref = Capture()
    master.run(scenario(stop=2.0), [ref])
    times, rows = np.concatenate(cap.times), np.concatenate(cap.rows)
    same = np.concatenate(ref.rows)[1000:]
    assert (rows[0] == same[0]).all() and not (rows[-1] == same[-1]).all()  # the state's point as it was, then kp
    assert times[0] == 10**9


# -- a run killed by SIGKILL ----------------------------------------------------------------


@pytest.mark.slow
def test_a_killed_run_restarts_from_its_last_state(tmp_path):
    saved, part, again, full = tmp_path / "long.state", tmp_path / "long.mcap", tmp_path / "b.mcap", tmp_path / "a.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", str(T2), "-o", str(part), "--stop-time", "900"]
        + ["--save-state", str(saved), "--save-state-every", "2"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 60
        while not (saved.exists() and st.read(saved).time_ns >= 20 * 10**9):
            assert proc.poll() is None and time.time() < deadline, proc.stderr.read()
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    state = st.read(saved)  # complete: written beside the name and renamed
    t = state.time_ns
    assert 20 * 10**9 <= t < 900 * 10**9 and state.k % 1000 == 999, t
    stop = t / 1e9 + 30
    assert frictwin("run", T2, "--stop-time", stop, "-o", again, "--from-state", saved).returncode == 0
    assert frictwin("run", T2, "--stop-time", stop, "-o", full).returncode == 0
    a, b = messages(full, t), messages(again)
    assert all(a[topic] == b[topic] for topic in a) and len(b["/plant"]) == 30_001


# -- refusals --------------------------------------------------------------------------------


def one_line(exc: pytest.ExceptionInfo) -> str:
    message = str(exc.value)
    assert "\n" not in message
    return message


def test_refusals_are_one_line_naming_what_is_wrong(tmp_path):
    path = tmp_path / "t2.state"
    master.run(scenario(stop=1.0), [], save_state=path)
    with pytest.raises(UserError) as exc:
        master.run(scenario("t1-sine-ii", stop=2.0), [], from_state=path)
    assert (
        one_line(exc)
        == f"{path}: a state of another scenario (name: 't2-tracking-ii' in the state, 't1-sine-ii' in this run)"
    )
    with pytest.raises(UserError) as exc:
        master.run(scenario(stop=2.0, jacobi=True), [], from_state=path)
    assert one_line(exc).endswith("(coupling: 'ordered' in the state, 'jacobi' in this run)")
    with pytest.raises(UserError) as exc:
        master.run(scenario(stop=1.0), [], from_state=path)
    assert one_line(exc) == f"--stop-time: 1.0 s is not after the time of the state {path} (1.0 s)"
    s = scenario(stop=2.0)
    s.instances["plant"].parameters["x1_start"] = 0.2
    with pytest.raises(UserError) as exc:
        master.run(s, [], from_state=path)
    assert one_line(exc).startswith("plant.x1_start: a fixed parameter of Pendulum (0.0 in the state")
    data = path.read_bytes()
    (tmp_path / "cut.state").write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError) as exc:
        st.read(tmp_path / "cut.state")
    assert one_line(exc).startswith(f"{tmp_path / 'cut.state'}: not a complete frictwin state file (truncated")
    offset = data.index(b"1SWF")  # "FWS1" little-endian, a flipped byte inside an FMU's state: the zip's CRC refuses it
    (tmp_path / "bad.state").write_bytes(data[:offset] + b"X" + data[offset + 1 :])
    with pytest.raises(UserError) as exc:
        st.read(tmp_path / "bad.state")
    assert "damaged" in one_line(exc)
    with zipfile.ZipFile(tmp_path / "v2.state", "w") as z:
        z.writestr("state.json", json.dumps({"format": "frictwin-state", "version": 2}))
    with pytest.raises(UserError) as exc:
        st.read(tmp_path / "v2.state")
    assert one_line(exc).endswith("a state file of format version 2; this frictwin reads version 1")
    s = scenario(stop=2.0)
    s.instances["controller"].fmi_version = 3
    with pytest.raises(UserError) as exc:
        master.run(s, [], from_state=path)
    assert "fmi_version: 2 in the state, 3 in this run" in one_line(exc)


def test_the_command_line_refuses_in_one_line_with_exit_code_2(tmp_path):
    path = tmp_path / "t2.state"
    master.run(scenario(stop=1.0), [], save_state=path)
    out, fifo = tmp_path / "x.mcap", tmp_path / "fifo.state"
    os.mkfifo(fifo)  # would block a reader or a writer that opened it
    for args, expected in (
        (["--from-state", path, "--stop-time", 2, "--set", "plant.x2_start=1"], "plant.x2_start: a fixed parameter"),
        (["--from-state", fifo, "--stop-time", 2], f"{fifo}: is a FIFO (named pipe), not a state file"),
        (["--save-state", fifo], f"--save-state {fifo}: is a FIFO (named pipe), not a state file"),
        (["--save-state", tmp_path], f"--save-state {tmp_path}: is a folder, not a state file"),
        (["--save-state-every", 1], "--save-state-every: needs --save-state FILE"),
        (["--from-state", tmp_path / "none.state"], f"{tmp_path / 'none.state'}: no such state file"),
    ):
        proc = frictwin("run", T2, "-o", out, *args)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
        assert proc.stderr.startswith(f"frictwin: error: {expected}"), proc.stderr
    assert not out.exists()


def test_what_cannot_be_restored_exactly_is_refused_naming_the_instance(tmp_path):
    if not REF.is_dir():
        pytest.skip(f"the FMI Reference FMUs are not at {REF}")
    cases = [
        ({"fmu": str(REF / "fmi2" / "VanDerPol.fmu"), "interface": "model-exchange"}, "a Model Exchange instance"),
        ({"fmu": str(REF / "fmi3" / "Clocks.fmu")}, "an FMU with Clocks"),
    ]
    gain = CORPUS / "OpenModelica+OMSimulator/testsuite/tests/resources/LinearTransformation/resources/Gain.fmu"
    if gain.is_file():
        cases.append(({"fmu": str(gain)}, "the FMU does not declare canGetAndSetFMUstate and canSerializeFMUstate"))
    identity = CORPUS / "open-simulation-platform+libcosim/tests/data/fmi1/identity.fmu"
    if identity.is_file():
        cases.append(({"fmu": str(identity)}, "FMI 1.0 has no FMU state"))
    for spec, why in cases:
        s = sc.from_dict({"name": "x", "stop_time": 0.01, "instances": {"it": spec}})
        with pytest.raises(UserError) as exc:
            master.run(s, [], save_state=tmp_path / "x.state")
        message = one_line(exc)
        assert message.startswith("instance 'it' (") and f"its state cannot be saved: {why}" in message, message
    assert not (tmp_path / "x.state").exists()


# -- forks ------------------------------------------------------------------------------------


def test_forks_continue_as_the_trunk_and_as_saved_runs_with_their_changes(tmp_path):
    ref = Capture()
    master.run(scenario(stop=3.0), [ref])
    trunk = Capture()
    with start(scenario(stop=3.0), [trunk]) as twin:
        assert twin.advance_to(1.0).samples == 1001
        same, faster, later = twin.fork(3)
        faster.set("controller.kp", 3200.0)
        later.advance_to(2.0)  # branches interleave: each keeps its own state
        logs = [Capture() for _ in range(3)]
        results = [b.run(observers=[log]) for b, log in zip((same, faster, later), logs, strict=True)]
        assert [r.samples for r in results] == [2001, 2001, 1001]
        twin.save_state(tmp_path / "trunk.state")
        assert twin.run().completed
        with pytest.raises(UserError, match="a fixed parameter|not a tunable parameter"):
            twin.fork(1)[0].set("plant.x1_start", 1.0)
    assert trunk.after(0) == ref.after(0)
    assert_equal_from(ref, logs[0], 10**9)
    assert_equal_from(ref, logs[2], 2 * 10**9)
    master.run(scenario(stop=1.0), [], save_state=tmp_path / "1s.state")
    s = scenario(stop=3.0)
    s.instances["controller"].parameters["kp"] = 3200.0
    saved = Capture()
    master.run(s, [saved], from_state=tmp_path / "1s.state")
    assert saved.after(0) == logs[1].after(0) and logs[1].after(0) != logs[0].after(0)
    assert [(c.name, c.new, c.k) for c in logs[1].changes] == [("controller.kp", 3200.0, 1000)]
    assert st.read(tmp_path / "trunk.state").k == 1000  # the trunk's state, saved while branches ran


def test_a_twin_started_from_a_state_file_and_a_memory_log(tmp_path):
    path = tmp_path / "t2.state"
    master.run(scenario(stop=1.0), [], save_state=path)
    ref, log = MemoryLog(), MemoryLog()
    master.run(scenario(stop=2.0), [ref])
    with start(scenario(stop=2.0), from_state=path) as twin:
        assert twin.time == 1.0
        result = twin.run(observers=[log])
    assert result.completed and result.samples == 1001
    a, b = ref.log(), log.log()
    assert set(a.topics) == set(b.topics)
    for name, topic in b.topics.items():
        assert topic.times_ns.tobytes() == a.topics[name].times_ns[1000:].tobytes()
        for field, values in topic.fields.items():
            assert values.tobytes() == a.topics[name].fields[field][1000:].tobytes(), (name, field)
