"""The master algorithm: fixed-step co-simulation on an integer-nanosecond time base.

Coupling ``ordered`` (default) propagates values at each communication point in the order
of the declared direct feedthrough, so sensor -> observer -> controller -> plant sees the
current sample, as a digital controller that samples, computes and holds within one period.
``jacobi`` sets every input from the outputs of the previous step, as libcosim and Ecos do.
A Jacobi sample holds the outputs read right after the step, before the transfer (libcosim's
and fmpy's sampling point); ``sample="after_transfer"`` reads them again after the transfer,
as Ecos reports them (only direct-feedthrough outputs differ; the trajectory is the same).

Observers (recording, progress) receive the samples once per batch (one simulated second),
never inside the per-step loop, which only copies the bus into a preallocated buffer.
"""

from __future__ import annotations

import ctypes
import json
import math
import signal
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from orchestrator.cosim.scenario import NS, Scenario
from orchestrator.cosim.slaves import OK_STATUS, SlaveError
from orchestrator.cosim.system import SET, System
from orchestrator.errors import UserError

COMPLETED, DIVERGED, ERROR, INTERRUPTED = "completed", "diverged", "error", "interrupted"
AFTER_STEP, AFTER_TRANSFER = "after_step", "after_transfer"  # where a Jacobi sample is taken


@dataclass
class Result:
    status: str = COMPLETED
    message: str = ""
    samples: int = 0  # communication points recorded
    end_ns: int = 0  # time of the last recorded sample
    wall_seconds: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.status == COMPLETED


@dataclass
class RunInfo:
    """What observers learn at the start of a run."""

    scenario: Scenario
    system: System
    columns: dict[str, list[tuple[str, int]]]  # instance -> [(variable, bus slot)]
    metadata: dict[str, str]


class Observer:
    """Receives the samples of a run in batches; recording and progress are observers."""

    def begin(self, info: RunInfo) -> None: ...

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None: ...

    def end(self, result: Result) -> None: ...


def metadata(scenario: Scenario, system: System) -> dict[str, str]:
    from components.core.version import package_version

    meta = {
        "scenario": scenario.name,
        "scenario_file": str(scenario.path or ""),
        "description": scenario.description,
        "start_time": repr(scenario.start_ns / NS),
        "stop_time": repr(scenario.stop_ns / NS),
        "step_size": repr(scenario.step_ns / NS),
        "step_ns": str(scenario.step_ns),
        "steps": str(scenario.n_steps),
        "coupling": scenario.coupling,
        "seed": str(scenario.seed),
        "frictwin_version": package_version(),
        "instances": ",".join(system.slaves),
        "connections": json.dumps([{"from": f"{c.source[0]}.{c.source[1]}", "to": f"{c.target[0]}.{c.target[1]}",
                                    "factor": c.factor, "offset": c.offset,
                                    "noise_variance": c.noise_variance, "quantum": c.quantum}
                                   for c in scenario.connections]),
    }
    for name, slave in system.slaves.items():
        info = slave.describe()
        meta[f"{name}.model"] = info["model"]
        meta[f"{name}.fmi_version"] = {"fmi2": "2.0", "fmi3": "3.0"}.get(info["implementation"], "python")
        meta[f"{name}.path"] = info["path"]
        meta[f"{name}.token"] = info["token"]
        meta[f"{name}.parameters"] = json.dumps(scenario.instances[name].parameters)
    return meta


class Master:
    """Runs one scenario; ``run()`` returns a Result and never raises for a failing model."""

    def __init__(self, scenario: Scenario, observers: list[Observer] = (), sample: str = AFTER_STEP) -> None:
        if sample not in (AFTER_STEP, AFTER_TRANSFER):
            raise ValueError(f"sample: expected {AFTER_STEP!r} or {AFTER_TRANSFER!r}, got {sample!r}")
        self.scenario = scenario
        self.observers = list(observers)
        self.sample = sample
        self._stop = [False]

    def run(self) -> Result:
        s = self.scenario
        try:
            system = System(s)
        except UserError as exc:
            raise UserError(f"{s.label}: {exc}") from None
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, self._request_stop)
        try:
            return self._run(system)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            system.close()

    def _request_stop(self, signum, frame) -> None:
        """Ctrl-C or SIGTERM: stop at the end of the current step; a second one stops at once."""
        if self._stop[0]:
            raise KeyboardInterrupt
        self._stop[0] = True

    def _run(self, system: System) -> Result:
        s = self.scenario
        n = s.n_steps
        jacobi = s.coupling == "jacobi"
        plan = system.jacobi_plan if jacobi else system.ordered_plan
        bus, bus_np = system.bind(plan, n + 1)
        columns: dict[str, list[tuple[str, int]]] = {}
        for inst, name in system.recorded:
            columns.setdefault(inst, []).append((name, system.slot[(inst, name)]))
        info = RunInfo(s, system, columns, metadata(s, system))
        rows = max(1, min(100_000, round(NS / s.step_ns)))  # one simulated second per batch
        buf = np.empty((rows, len(bus_np)))
        times = np.empty(rows, dtype=np.int64)
        result = Result()
        clock = time.perf_counter()
        for obs in self.observers:
            obs.begin(info)

        acts = [(a.kind == SET, a.plain, a.special, a.call[0], a.call[1], a) for a in plan]
        t_cell, h_cell = ctypes.c_double(), ctypes.c_double(s.step_ns / NS)
        steps = [(*slave.stepper(t_cell, h_cell), slave) for slave in system.slaves.values()]
        state = {"row": 0, "k": 0}
        stop = self._stop

        def fail(slave, what: str, t: float) -> SlaveError:
            return SlaveError(f"instance '{slave.name}' ({slave.model}): {what} failed at t={t:.9g} s: "
                              f"{slave.last_message()}")

        def transfer(tr, k: int) -> float:
            c = tr.connection
            value = bus[tr.source] * c.factor + c.offset
            if tr.noise is not None:
                value += tr.noise[k]
            if c.quantum > 0.0:
                value = c.quantum * math.floor(value / c.quantum + 0.5)
            return value

        def exchange(actions, k: int, t: float) -> None:
            for is_set, plain, special, f, args, action in actions:
                if is_set:
                    for src, dst in plain:
                        bus[dst] = bus[src]
                    for tr in special:
                        bus[tr.target] = transfer(tr, k)
                if f(*args) > OK_STATUS:
                    raise fail(action.slave, "set" if is_set else "get", t)

        def flush(upto: int) -> None:
            """Hand rows [0, upto) to the observers, stopping at the first non-finite value."""
            block = buf[:upto]
            finite = np.isfinite(block).all(axis=1)
            bad = int(np.argmin(finite)) if not finite.all() else -1
            good = upto if bad < 0 else bad
            if good:
                for obs in self.observers:
                    obs.samples(times[:good], buf[:good])
                result.samples += good
                result.end_ns = int(times[good - 1])
            if bad >= 0:
                slot = int(np.argmin(np.isfinite(buf[bad])))
                inst, name = next(key for key, value in system.slot.items() if value == slot)
                raise _NonFinite(f"instance '{inst}' variable '{name}' is not finite "
                                 f"({buf[bad, slot]}) at t={times[bad] / NS:.9g} s")

        try:
            for slave in system.slaves.values():
                params = s.instances[slave.name].parameters
                try:
                    slave.start(s.start_ns / NS, params)
                except Exception as exc:
                    raise SlaveError(f"instance '{slave.name}' ({slave.model}): initialisation failed: "
                                     f"{slave.last_message() if slave.messages else exc}") from None
            exchange(acts, 0, s.start_ns / NS)
            for slave in system.slaves.values():
                try:
                    slave.exit_initialization()
                except Exception:
                    raise fail(slave, "exitInitializationMode", s.start_ns / NS) from None
            if jacobi:
                exchange([x for x in acts if not x[0]], 0, s.start_ns / NS)
                acts_after = [x for x in acts if not x[0]]
                acts_before = [x for x in acts if x[0]] + (acts_after if self.sample == AFTER_TRANSFER else [])
            else:
                acts_before, acts_after = acts, []
            t_ns = s.start_ns
            row = 0
            for k in range(n + 1):
                state["k"] = k
                t = t_ns / NS
                exchange(acts_before, k, t)
                buf[row] = bus_np
                times[row] = t_ns
                row += 1
                state["row"] = row
                if row == rows:
                    row = state["row"] = 0
                    flush(rows)
                if k == n:
                    break
                if stop[0]:
                    raise KeyboardInterrupt
                t_cell.value = t
                for f, args, slave in steps:
                    if f(*args) > OK_STATUS:
                        raise fail(slave, "doStep", t)
                if acts_after:
                    exchange(acts_after, k + 1, (t_ns + s.step_ns) / NS)
                t_ns += s.step_ns
            flush(row)
        except KeyboardInterrupt:
            result.status, result.message = INTERRUPTED, f"interrupted at step {state['k']}"
            self._salvage(flush, state, result)
        except _NonFinite as exc:
            result.status, result.message = DIVERGED, str(exc)
        except SlaveError as exc:
            text = str(exc)
            diverged = "non-finite" in text or "integrator failed" in text
            result.status, result.message = (DIVERGED if diverged else ERROR), text
            self._salvage(flush, state, result)
        except UserError:
            raise
        result.wall_seconds = time.perf_counter() - clock
        for obs in self.observers:
            obs.end(result)
        return result

    @staticmethod
    def _salvage(flush, state: dict, result: Result) -> None:
        """Keep the rows recorded before the run stopped."""
        try:
            flush(state["row"])
        except _NonFinite as exc:
            result.status, result.message = DIVERGED, str(exc)


class _NonFinite(Exception):
    pass


def run(scenario: Scenario, observers: list[Observer] = (), sample: str = AFTER_STEP) -> Result:
    """Co-simulate a scenario with the given observers (``sample``: see the module docstring)."""
    return Master(scenario, observers, sample).run()
