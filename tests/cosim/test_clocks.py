"""FMI 3.0 Clocks through ``python -m orchestrator run`` (``orchestrator.cosim.slaves.clocks``).

Independent expectations: the FMUs driven by hand through fmpy's own bindings, following the
standard's calling sequences (fmpy 0.3.32's ``simulate_fmu`` runs no clocks: it never calls
fmi3SetClock, and it has no Scheduled Execution loop), and the tick table the Reference FMU
``Clocks`` documents in its modelDescription (inClock1 every second, inClock2 at 0, 1, 8, 9 s,
inClock3 at 4 s). The Reference FMUs ship no ``Clocks_out.csv``.

* ``Clocks`` (Reference FMU, Scheduled Execution only): constant, triggered (driven by a table's
  Boolean column) and countdown input clocks, a triggered output clock.
* ``periodic_clock`` (Altair Activate 2023, third-party corpus; CS with event mode and ME): a
  constant 0.2 s input clock, also declared fixed or tunable without an interval (asked from the
  FMU), at communication steps that divide the period and that do not.
"""

from __future__ import annotations

import ctypes
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_fmus import REFERENCE_DIR, fmu_path, frictwin_run
from orchestrator.paths import ROOT

ACTIVATE = (
    ROOT.parent
    / "shared"
    / "third-party-fmus"
    / "INTO-CPS-Association+maestro"
    / "maestro"
    / "src"
    / "test"
    / "resources"
    / "fmi3"
    / "periodic_clock.fmu"
)
needs_reference = pytest.mark.skipif(not REFERENCE_DIR.exists(), reason=f"no Reference FMUs at {REFERENCE_DIR}")
needs_activate = pytest.mark.skipif(not ACTIVATE.exists(), reason=f"the third-party corpus is not at {ACTIVATE}")
NS = 1_000_000_000
COUNTERS = ["inClock1Ticks", "inClock2Ticks", "inClock3Ticks", "totalInClockTicks", "result2", "output3"]


def _patched(path: Path, tmp: Path, *replacements: tuple[str, str]) -> Path:
    """A copy of an FMU whose modelDescription has the given text replacements."""
    out = tmp / path.name
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in replacements:
                    assert old in text, old
                    text = text.replace(old, new)
                data = text.encode()
            dst.writestr(item, data)
    return out


def _scenario(fmu: Path, stop: float, step: float, *instance: str, record: list[str] | None = None) -> str:
    """A one-instance scenario (instance ``m``); ``instance``: more lines of its table."""
    text = [f"stop_time = {stop!r}", f"step = {step!r}", "[instances.m]", f'fmu = "{fmu}"', *instance]
    if record is not None:
        text += ["[record]", "m = [" + ", ".join(f'"{r}"' for r in record) + "]"]
    return "\n".join(text) + "\n"


def _one_line_refusal(run, *parts: str) -> str:
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    for part in parts:
        assert part in lines[0], lines[0]
    return lines[0]


# -- Reference FMU Clocks: Scheduled Execution --------------------------------------------------


def _clocks_scenario(tmp: Path, step: float, driven: bool = True, seconds=(0, 1, 8, 9)) -> str:
    """Clocks at ``step``; inClock2 driven by a table true at the points of ``seconds`` only (a
    clock driven by a Boolean ticks at every communication point where it is true)."""
    rows = "".join(f"{s},true\n{s + step / 2!r},false\n" for s in seconds)
    (tmp / "ticks.csv").write_text(f"t,tick\n{rows}10,false\n")
    lines = [f"stop_time = 10.0\nstep = {step!r}"]
    if driven:
        lines += [
            'connections = ["trigger.tick -> m.inClock2"]',
            '[instances.trigger]\ntable = "ticks.csv"\ninterpolation = "hold"',
        ]
    lines += [
        f'[instances.m]\nfmu = "{fmu_path("Clocks", 3)}"',
        '[record]\nm = ["inClock1", "inClock2", "inClock3", "outClock", ' + ", ".join(f'"{c}"' for c in COUNTERS) + "]",
    ]
    return "\n".join(lines) + "\n"


def _clocks_by_hand(seconds=(0, 1, 8, 9)) -> dict[int, dict]:
    """Clocks through fmpy's Scheduled Execution bindings, by the standard: at each second the
    partitions due, by priority (inClock1, then inClock2 at 0, 1, 8, 9 s), the countdown clock's
    partition when clockUpdate announced it; output clocks and countdown intervals asked in
    clockUpdate. The values after each second's activations, by second."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import (
        FMU3ScheduledExecution,
        fmi3ClockUpdateCallback,
        fmi3LockPreemptionCallback,
        fmi3LogMessageCallback,
        fmi3UnlockPreemptionCallback,
    )

    path = fmu_path("Clocks", 3)
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3ScheduledExecution(
        guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier="Clocks", instanceName="m"
    )
    state = {"out": False, "countdown": None, "now": 0.0}

    def update(env):
        value = (ctypes.c_bool * 1)()
        fmu.fmi3GetClock(fmu.component, (ctypes.c_uint * 1)(vr["outClock"]), 1, value)
        state["out"] = state["out"] or bool(value[0])
        interval, qualifier = (ctypes.c_double * 1)(), (ctypes.c_int * 1)()
        fmu.getIntervalDecimal((ctypes.c_uint * 1)(vr["inClock3"]), interval, qualifier)
        if qualifier[0] == 2:
            state["countdown"] = state["now"] + interval[0]

    callbacks = (
        fmi3LogMessageCallback(lambda *a: None),
        fmi3ClockUpdateCallback(update),
        fmi3LockPreemptionCallback(lambda: None),
        fmi3UnlockPreemptionCallback(lambda: None),
    )
    fmu.component = fmu.fmi3InstantiateScheduledExecution(b"m", md.guid.encode(), b"", False, False, None, *callbacks)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    rows = {}
    for second in range(11):
        state["now"], state["out"], ticked = float(second), False, {"inClock1"}
        fmu.activateModelPartition(vr["inClock1"], float(second))
        if second in seconds:
            fmu.activateModelPartition(vr["inClock2"], float(second))
            ticked.add("inClock2")
        if state["countdown"] is not None and state["countdown"] <= second:
            state["countdown"] = None
            fmu.activateModelPartition(vr["inClock3"], float(second))
            ticked.add("inClock3")
        values = dict(zip(COUNTERS, fmu.getInt32([vr[c] for c in COUNTERS]), strict=True))
        rows[second] = {
            **values,
            "outClock": state["out"],
            **{c: c in ticked for c in ("inClock1", "inClock2", "inClock3")},
        }
    fmu.terminate()
    fmu.freeInstance()
    return rows


@needs_reference
@pytest.mark.parametrize(("step", "seconds"), [(1e-3, (0, 1, 8, 9)), (0.4, (0, 8))])
def test_reference_clocks_runs_scheduled_as_fmpy_driven_by_hand_and_its_tick_table(step, seconds, tmp_path):
    """Every second's values equal fmpy's by-hand run; between ticks the clocked values hold and
    the clocks read false; at 1 ms the counters follow the modelDescription's table. At 0.4 s
    inClock1's ticks fall between communication points (but at 4 and 8 s): each partition runs at its own time and
    the point after it shows it (its clock true, the counters after it); inClock2 is triggered at
    the points 0 and 8 s."""
    run = frictwin_run(_clocks_scenario(tmp_path, step, seconds=seconds), tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    assert run.metadata["frictwin.run"]["m.fmi_version"] == "3.0"
    times = run.times_ns["/m"]
    messages = run.messages["/m"]
    theirs = _clocks_by_hand(seconds)
    step_ns = round(step * NS)
    for t, message in zip(times.tolist(), messages, strict=True):
        ticks = [s for s in range(11) if t - step_ns < s * NS <= t]  # the second that ticked in this step
        expected = theirs[ticks[-1] if ticks else t // NS]
        for name in COUNTERS:
            assert message[name] == expected[name], (t, name, message, expected)
        for clock in ("inClock1", "inClock2", "inClock3", "outClock"):
            assert message[clock] == (bool(ticks) and expected[clock]), (t, clock, message)
    last = theirs[9]
    assert (last["inClock1Ticks"], last["inClock2Ticks"], last["inClock3Ticks"], last["totalInClockTicks"]) == (
        10,
        len(seconds),
        1,
        11 + len(seconds),
    )  # the table: inClock1 every second, inClock3 at 4 s
    assert [s for s in range(11) if theirs[s]["inClock3"]] == [4]
    assert sum(m["inClock1"] for m in messages) == 11 and sum(m["inClock2"] for m in messages) == len(seconds)
    assert sum(m["outClock"] for m in messages) == sum(theirs[s]["outClock"] for s in range(11)) > 0


@needs_reference
def test_a_triggered_input_clock_without_a_driver_is_refused_in_one_line(tmp_path):
    run = frictwin_run(_clocks_scenario(tmp_path, 1e-3, driven=False), tmp_path)
    _one_line_refusal(run, "input clock 'inClock2' (input clock, intervalVariability=\"triggered\") has no driver")


@needs_reference
def test_an_output_clock_that_is_not_triggered_is_refused_in_one_line(tmp_path):
    fmu = _patched(
        fmu_path("Clocks", 3),
        tmp_path,
        (
            'causality="output" intervalVariability="triggered"',
            'causality="output" intervalVariability="constant" intervalDecimal="1.0"',
        ),
    )
    run = frictwin_run(_scenario(fmu, 1.0, 1e-3), tmp_path / "run")
    _one_line_refusal(
        run,
        "clock 'outClock' (output clock, intervalVariability=\"constant\", every 1 s): an output "
        "clock must be triggered",
    )


# -- Altair Activate periodic_clock: co-simulation with event mode, model exchange -----------


def _activate_by_hand(fmu_file: Path, stop_ns: int, step_ns: int, period_ns: int = 200_000_000) -> np.ndarray:
    """periodic_clock through fmpy's FMU3Slave, by the standard: instantiated with event mode,
    the clock set in the event mode after initialisation (its tick at 0) and at every tick,
    doStep cut at the ticks inside a step; (out1, out2, out3) at every communication point."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmu_file))
    fmu = FMU3Slave(
        guid=md.guid, unzipDirectory=extract(str(fmu_file)), modelIdentifier="periodic_clock", instanceName="m"
    )
    fmu.instantiate(eventModeUsed=True, logMessage=lambda *a: None)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()

    def tick() -> None:
        fmu.setClock([2], [True])
        while fmu.updateDiscreteStates()[0]:
            pass
        fmu.enterStepMode()

    tick()
    rows = [fmu.getFloat64([4, 5, 6])]
    t = 0
    while t < stop_ns:
        end = t + step_ns
        ticks = [k * period_ns for k in range(t // period_ns + 1, end // period_ns + 1) if t < k * period_ns <= end]
        for stop in [*ticks, end] if not ticks or ticks[-1] != end else ticks:
            fmu.doStep(t / NS, (stop - t) / NS)
            t = stop
            if stop in ticks:
                fmu.enterEventMode()
                tick()
        rows.append(fmu.getFloat64([4, 5, 6]))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(rows)


def _outputs(run) -> np.ndarray:
    return np.array([run.values(n) for n in ("out1", "out2", "out3")]).T


@needs_activate
@pytest.mark.parametrize("step", [0.01, 0.03])
def test_activate_co_simulation_with_event_mode_equals_fmpy_by_hand(step, tmp_path):
    """10 ms divides the 0.2 s period (ticks on communication points); 30 ms does not: the steps
    are cut at the ticks (the FMU can vary its step). Bit for bit fmpy's by-hand run at the same
    points; SampleClock true exactly at the points whose step held a tick."""
    stop = 2.1
    run = frictwin_run(_scenario(ACTIVATE, stop, step, record=["out1", "out2", "out3", "SampleClock"]), tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    step_ns = round(step * NS)
    theirs = _activate_by_hand(ACTIVATE, round(stop * NS), step_ns)
    assert np.array_equal(_outputs(run), theirs)
    times = run.times_ns["/m"].tolist()
    ticked = [t for t, m in zip(times, run.messages["/m"], strict=True) if m["SampleClock"]]
    assert ticked == [t for t in times if any(t - step_ns < k * 200_000_000 <= t for k in range(11))]
    assert len(ticked) == 11
    assert _outputs(run)[:, 0].max() > 1.0  # out1 moved: the clock's partition ran


@needs_activate
@pytest.mark.parametrize("kind", ["fixed", "tunable"])
def test_a_fixed_or_tunable_clock_without_an_interval_asks_the_fmu(kind, tmp_path):
    """Declared without intervalDecimal, the interval (0.2 s) and shift come from
    fmi3GetIntervalDecimal / fmi3GetShiftDecimal in initialisation mode: the run equals fmpy's."""
    fmu = _patched(
        ACTIVATE,
        tmp_path,
        ('intervalVariability="constant"   intervalDecimal="0.2"   shiftDecimal="0"', f'intervalVariability="{kind}"'),
    )
    run = frictwin_run(_scenario(fmu, 1.0, 0.01), tmp_path / "run")
    assert run.returncode == 0 and run.status == "completed", run.stderr
    assert np.array_equal(_outputs(run), _activate_by_hand(ACTIVATE, NS, 10_000_000))


@needs_activate
@pytest.mark.parametrize("step", [0.01, 0.03])
def test_activate_model_exchange_ticks_as_time_events(step, tmp_path):
    """Model exchange (CVODE at 1e-10) against the FMU's own co-simulation at the same points:
    the ticks land at the same times (out1's jumps), the values agree to the solvers' accuracy."""
    stop = 2.1
    run = frictwin_run(
        _scenario(
            ACTIVATE,
            stop,
            step,
            'interface = "model-exchange"',
            "tolerance = 1e-10",
            record=["out1", "out2", "out3", "SampleClock"],
        ),
        tmp_path,
    )
    assert run.returncode == 0 and run.status == "completed", run.stderr
    theirs = _activate_by_hand(ACTIVATE, round(stop * NS), round(step * NS))
    ours = _outputs(run)
    assert np.max(np.abs(ours - theirs) / np.max(np.abs(theirs), axis=0)) < 1e-6
    assert sum(m["SampleClock"] for m in run.messages["/m"]) == 11


@needs_activate
def test_clock_refusals_for_co_simulation_are_one_line(tmp_path):
    """Without event mode a CS FMU's clocks cannot tick; without variable steps a tick between
    communication points cannot be reached."""
    no_events = _patched(ACTIVATE, tmp_path, ('hasEventMode="true"', 'hasEventMode="false"'))
    run = frictwin_run(_scenario(no_events, 1.0, 0.01), tmp_path / "a")
    _one_line_refusal(
        run,
        "clock 'SampleClock' (input clock, intervalVariability=\"constant\", every 0.2 s): its "
        "Co-Simulation interface has no event mode",
    )
    (tmp_path / "b").mkdir()
    fixed = _patched(
        ACTIVATE,
        tmp_path / "b",
        ('canHandleVariableCommunicationStepSize="true"', 'canHandleVariableCommunicationStepSize="false"'),
    )
    run = frictwin_run(_scenario(fixed, 0.99, 0.03), tmp_path / "c")
    _one_line_refusal(run, "clock 'SampleClock'", "ticks between communication points of the 0.03 s step")
    run = frictwin_run(_scenario(fixed, 1.0, 0.05), tmp_path / "d")  # 50 ms divides 0.2 s: it runs
    assert run.returncode == 0 and run.status == "completed", run.stderr


@needs_reference
def test_an_output_clock_drives_another_instances_triggered_input_clock(tmp_path):
    """a.outClock -> b.inClock2: b's partition 2 runs exactly at the points where a's output clock
    ticked (2, 6 and 9 s, fmpy's by-hand run of a), once each."""
    text = (
        _clocks_scenario(tmp_path, 1e-3)
        .replace("[instances.m]", "[instances.a]")
        .replace("trigger.tick -> m.inClock2", 'trigger.tick -> a.inClock2", "a.outClock -> b.inClock2')
    )
    text = (
        text.split("[record]")[0] + f'[instances.b]\nfmu = "{fmu_path("Clocks", 3)}"\n'
        '[record]\na = ["outClock"]\nb = ["inClock2Ticks", "inClock1Ticks"]\n'
    )
    run = frictwin_run(text, tmp_path)
    assert run.returncode == 0 and run.status == "completed", run.stderr
    theirs = _clocks_by_hand()
    out = [t for t, m in zip(run.times_ns["/a"].tolist(), run.messages["/a"], strict=True) if m["outClock"]]
    assert out == [s * NS for s in range(11) if theirs[s]["outClock"]] == [2 * NS, 6 * NS, 9 * NS]
    b = run.messages["/b"]
    steps = [
        t
        for t, prev, m in zip(run.times_ns["/b"].tolist()[1:], b, b[1:], strict=False)
        if m["inClock2Ticks"] != prev["inClock2Ticks"]
    ]
    assert steps == out and b[-1]["inClock2Ticks"] == 3 and b[-1]["inClock1Ticks"] == 11
