"""What-if forks of a run in one process: ``start`` a scenario, advance it, ``fork`` branches that
share its instances, each going on with its own parameter changes into its own log.

    with start(scenario) as twin:
        twin.advance_to(10.0)
        for branch, kp in zip(twin.fork(2), (1600.0, 3200.0)):
            branch.set("controller.kp", kp)
            branch.run(observers=[MemoryLog()])  # 10 s .. the stop time, its log starting at 10 s
The twin that steps holds the slaves; a switch keeps the other's state in memory (fmi2GetFMUstate).
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

from orchestrator.cosim.fmi.variables import coerce
from orchestrator.cosim.run import state
from orchestrator.cosim.run.algorithm import AFTER_STEP, Algorithm
from orchestrator.cosim.run.loop import Execution
from orchestrator.cosim.run.master import settle
from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.run.system import System
from orchestrator.cosim.supervision.controls import Change, read_value, write_value
from orchestrator.cosim.supervision.guard import CallMarker
from orchestrator.cosim.timebase import NS, seconds_to_ns
from orchestrator.errors import UserError

__all__ = ["Twin", "start"]


class _Shared:
    """The system of one ``start``, its algorithm, and which twin's state its slaves hold."""

    def __init__(self, scenario: Scenario, session: Session | None, sample: str) -> None:
        self.scenario = scenario
        self.system = System(scenario, session)
        try:
            state.refuse_unsaveable(self.system, serialize=False)
            self.algorithm = Algorithm(self.system, scenario, sample, CallMarker())
            self.algorithm.initialize()
        except BaseException:
            self.system.close()
            raise
        self.owner: Twin | None = None
        self.twins: list[Twin] = []
        self.closed = False

    def take(self) -> tuple[dict, bytes]:
        """Every slave's state in memory, and the bus."""
        snaps = {}
        try:
            for name, slave in self.system.slaves.items():
                snaps[name] = slave.snapshot()
        except BaseException:
            self.release((snaps, b""))
            raise
        return snaps, bytes(self.algorithm.bus)

    def put(self, snapshot: tuple[dict, bytes]) -> None:
        snaps, bus = snapshot
        for name, slave in self.system.slaves.items():
            slave.restore(snaps[name])
        ctypes.memmove(self.algorithm.bus, bus, len(bus))

    def release(self, snapshot: tuple[dict, bytes] | None) -> None:
        if snapshot is not None and not self.closed:
            for name, snap in snapshot[0].items():
                self.system.slaves[name].release(snap)

    def close(self) -> None:
        for twin in self.twins:
            twin._end_observers()
            self.release(twin._snapshot)
            twin._snapshot = None
        self.closed = True
        self.system.close()


class Twin:
    """A run paused at a communication point (``time``), which advances, forks and saves.

    ``set(name, value)`` changes a tunable parameter or an input (``instance.variable``) from
    the twin's point on: its sample there keeps the old value, the step from it has the new one
    (observers hear of it as a ``Change``). ``advance_to(t)`` steps to t, handing the samples to
    the twin's observers; ``run(stop, observers)`` does so to the stop time (default the
    scenario's), ``observers`` (if given) being a new log that starts at the twin's point, and
    ends them. ``fork(n)``: n twins at this point. A twin whose run ended (diverged, error,
    terminated) does not advance again."""

    def __init__(self, shared: _Shared, k: int, exchanged: bool, snapshot: tuple | None = None) -> None:
        self._shared, self.k, self._exchanged, self._snapshot = shared, k, exchanged, snapshot
        self._observers: list[Observer] = []
        self._recorded = False  # point k's sample is with the observers already
        self._changes: list[tuple[str, object]] = []
        self._ended = self._closed = False
        self.result = Result()
        shared.twins.append(self)

    @property
    def time(self) -> float:
        s = self._shared.scenario
        return (s.start_ns + self.k * s.step_ns) / NS

    # -- what a twin does --------------------------------------------------------------

    def set(self, name: str, value: object) -> None:
        """``instance.variable`` = ``value`` from this point on (tunable parameters and inputs of a
        number or Boolean type); UserError for another name or a bad value."""
        slave, var = self._variable(name)
        self._changes.append((name, coerce(var, value, name)))

    def advance_to(self, t: float) -> Result:
        """Step to time ``t`` (a communication point, at most the scenario's stop time)."""
        s = self._shared.scenario
        target = (seconds_to_ns(float(t), "advance_to") - s.start_ns) / s.step_ns
        if target != int(target) or not self.k <= target <= s.n_steps:
            raise UserError(
                f"advance_to({t!r}): expected a communication point from t={self.time:g} s to the stop time "
                f"{s.stop_ns / NS:g} s, a whole number of {s.step_ns / NS:g} s steps from the start"
            )
        self._usable()
        self._activate()
        self._apply()
        k = int(target)
        if k == self.k and self._exchanged and (self._recorded or not self._observers):
            return self.result
        execution = Execution(self._shared.algorithm, self._observers, self.result, [False])
        execution.first, execution.last = self.k, k
        if self._exchanged:
            execution.resume = "record" if self._observers and not self._recorded else "continue"
        clock = time.perf_counter()
        try:
            execution.run()
            self.k = k
        except BaseException as exc:  # noqa: BLE001 - each ending is a status (``settle``)
            self._ended, self.k = True, execution.k
            failure = settle(self.result, exc, self._shared.algorithm, execution)
            if failure is not None:
                raise
        finally:
            self.result.wall_seconds += time.perf_counter() - clock
            self._exchanged, self._recorded = True, bool(self._observers)
        return self.result

    def run(self, stop: float | None = None, observers: list[Observer] | None = None) -> Result:
        """``advance_to(stop)`` (default the scenario's stop time) into ``observers`` if given (a
        new log from this point), then end the observers; how the run went."""
        if observers is not None:
            self.observe(observers)
        stop = self._shared.scenario.stop_ns / NS if stop is None else stop
        if not self._ended:
            self.advance_to(stop)
        result = replace(self.result)
        self._end_observers()
        return result

    def observe(self, observers: list[Observer]) -> None:
        """Hand the samples from this point on (this one first) to ``observers`` (the ones
        before are ended first)."""
        self._usable()
        self._end_observers()
        sh = self._shared
        info = RunInfo(sh.scenario, sh.system, sh.algorithm.columns)
        info.metadata.update(forked_at=repr(self.time))
        self.result = Result(notes=list(sh.system.notes))
        for obs in observers:
            obs.begin(info)
        self._observers, self._recorded = list(observers), False

    def fork(self, n: int) -> list[Twin]:
        """n twins at this point, each with its own state (and no observers, no changes)."""
        self._usable()
        self._activate()
        return [Twin(self._shared, self.k, self._exchanged, self._shared.take()) for _ in range(n)]

    def save_state(self, path: str | Path) -> None:
        """Write the twin's state to a state file (``frictwin run --from-state`` continues it)."""
        self._usable()
        if not self._exchanged:
            raise UserError("save_state: advance the twin first (a state is taken at a communication point)")
        state.refuse_unsaveable(self._shared.system)
        self._activate()
        state.write(state.capture(self._shared.algorithm, self.k), Path(path))

    def close(self) -> None:
        """End this twin's observers and free its state; the twin ``start`` gave frees everything."""
        sh = self._shared
        if sh.closed:
            return
        if self is sh.twins[0]:
            sh.close()
            return
        self._end_observers()
        sh.release(self._snapshot)
        self._snapshot, self._closed = None, True
        if sh.owner is self:
            sh.owner = None

    def __enter__(self) -> Twin:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- inside ------------------------------------------------------------------------

    def _usable(self) -> None:
        if self._shared.closed or self._closed:
            raise UserError("this twin is closed")
        if self._ended:
            raise UserError(f"the twin's run ended at t={self.time:g} s ({self.result.status}: {self.result.message})")

    def _activate(self) -> None:
        """The slaves hold this twin's state (the other twin's kept in memory)."""
        sh = self._shared
        if sh.owner is self:
            return
        if sh.owner is not None and not (sh.owner._ended or sh.owner._closed):
            sh.owner._snapshot = sh.take()
        sh.put(self._snapshot)
        sh.release(self._snapshot)
        self._snapshot, sh.owner = None, self

    def _variable(self, name: str):
        inst, _, var_name = name.partition(".")
        slave = self._shared.system.slaves.get(inst)
        var = slave.variables.get(var_name) if slave is not None else None
        if var is None or var_name not in state._settable(slave):
            raise UserError(
                f"{name}: not a tunable parameter or input of a number or Boolean type "
                f"(settable: instance.variable of {', '.join(self._shared.system.slaves)})"
            )
        return slave, var

    def _apply(self) -> None:
        """The changes asked for, set now (before the step from this point)."""
        changes, self._changes = self._changes, []
        s = self._shared.scenario
        t_ns = s.start_ns + self.k * s.step_ns
        for name, value in changes:
            slave, var = self._variable(name)
            old = read_value(slave, var)
            error = write_value(slave, var, value)
            if error:
                raise UserError(f"{name}: the instance refused {value!r} at t={t_ns / NS:g} s: {error}")
            for obs in self._observers:
                obs.changed(Change(t_ns, self.k, self.k, t_ns, name, old, value))

    def _end_observers(self) -> None:
        observers, self._observers = self._observers, []
        for obs in observers:
            obs.end(self.result)


def start(
    scenario: Scenario,
    observers: list[Observer] = (),
    *,
    from_state: state.SavedState | str | Path | None = None,
    session: Session | None = None,
    sample: str = AFTER_STEP,
) -> Twin:
    """A scenario's run, initialised and paused at its start (or at a saved state's point, the
    parameters the scenario sets otherwise changed there), handing its samples to ``observers``.
    Its slaves must be able to get and set their state (``Slave.state_refusal``)."""
    saved = None
    if from_state is not None:
        saved = from_state if isinstance(from_state, state.SavedState) else state.read(Path(from_state))
        state.check_scenario(saved, scenario)
    shared = _Shared(scenario, session, sample)
    try:
        twin = Twin(shared, 0, False)
        shared.owner = twin
        if saved is not None:
            restoring = state.Restoring(saved, shared.algorithm)
            target = SimpleNamespace(first=0, resume="")
            changes = [(f"{c.instance}.{c.name}", c.value) for c in restoring.changes]
            restoring.changes = []
            restoring.apply(target)
            twin.k, twin._exchanged = saved.k, True
            twin._changes = changes + [(name, value) for name, value, _ in saved.pending]
        if observers:
            twin.observe(list(observers))
    except BaseException:
        shared.close()
        raise
    return twin
