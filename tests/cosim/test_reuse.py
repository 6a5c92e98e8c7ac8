"""Repeated runs in one process (``cosim.reuse.Session``): a reset instance reproduces a new one.

Every case runs a scenario with fresh instances twice, with two parameter sets P and Q, then
in one session Q, P, Q: each run in the session equals the fresh run of its parameters bit for
bit (every sample of every signal, the status and message), after the slaves were reset rather
than made again (the session's counters say so). Cases: T1 (I&I, SM), T2, hydro, FMI 2.0 and
3.0, Python implementations, Model Exchange Reference FMUs beside co-simulation FMUs, input
tables. Then runs that diverged, were interrupted, or terminated before the reused one, and a
slave that cannot be reset (replaced by a new one).
"""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import run_scenario
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Master
from orchestrator.cosim.run.observers import Observer
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.status import RunStatus
from orchestrator.paths import ROOT, SCENARIO_DIR

REF = ROOT.parent / "shared" / "reference-fmus"


class Capture(Observer):
    """Every sample of a run, as the master hands them over."""

    def begin(self, info) -> None:
        self.times, self.rows = [], []

    def samples(self, times_ns, values) -> None:
        self.times.append(times_ns.copy())
        self.rows.append(values.copy())

    def end(self, result) -> None:
        self.result = result

    def run(self) -> tuple:
        """What must be equal: status, message, sample times and every value's bits."""
        times = np.concatenate(self.times) if self.times else np.array([], dtype=np.int64)
        rows = np.concatenate(self.rows) if self.rows else np.zeros((0, 0))
        return self.result.status, self.result.message, times.tobytes(), rows.shape, rows.tobytes()


def file(name: str, stop: float, fmi: int | None = None, python: tuple[str, ...] = ()):
    """A shipped scenario, stopped at ``stop``, its FMUs of FMI ``fmi``, ``python`` instances in Python."""

    def make():
        s = sc.load(SCENARIO_DIR / f"{name}.toml")
        sc.apply_overrides(s, stop_time=stop)
        for inst in s.instances.values():
            if fmi is not None:
                inst.fmi_version = fmi
            if inst.name in python:
                inst.implementation = "python"
        return s

    return make


def reference_mix():
    """SignalSource (CS 2.0) -> Feedthrough (ME 3.0); VanDerPol (ME 2.0) -> Sensor (CS 3.0)."""
    if not REF.is_dir():
        pytest.skip(f"the FMI Reference FMUs are not at {REF}")

    def me(model: str, fmi: int) -> dict:
        return {"fmu": str(REF / f"fmi{fmi}" / f"{model}.fmu"), "interface": "model-exchange", "tolerance": 1e-8}

    return sc.from_dict(
        {
            "name": "me",
            "stop_time": 2.0,
            "step": 0.001,
            "connections": ["src.u -> ft.Float64_continuous_input", "vdp.x0 -> sensor.x"],
            "instances": {
                "src": {"model": "SignalSource", "fmi_version": 2, "parameters": {"kind": 0, "A": 1.0, "omega": 3.0}},
                "ft": me("Feedthrough", 3),
                "vdp": me("VanDerPol", 2),
                "sensor": {"model": "Sensor", "fmi_version": 3, "parameters": {"noise_variance": 1e-4}},
            },
        }
    )


CASES = {  # name: (scenario factory, parameters P, parameters Q)
    "t1-ii-fmi2": (file("t1-sine-ii", 2.0), [], ["plant.vartheta=40", "observer.k1=2"]),
    "t1-sm-fmi3": (file("t1-sine-sm-good-prior", 2.0, fmi=3), [], ["observer.alpha1=3", "observer.gamma0=2"]),
    "t2-ii": (file("t2-tracking-ii", 2.0), ["controller.kv=900"], ["controller.kv=1300", "sensor.seed=7"]),
    "hydro-sm-fmi3": (file("hydro-1-sm", 0.5, fmi=3), [], ["observer.L=500", "source.A=10"]),
    "hydro-ii": (file("hydro-1-ii", 0.5), [], ["source.omega=150"]),
    "t1-python": (file("t1-sine-ii", 0.3, python=("plant", "observer")), [], ["plant.vartheta=40"]),
    "model-exchange": (reference_mix, [], ["src.A=2", "vdp.mu=2"]),
    "table": (file("twin-replay-sines-ii", 2.0), [], ["observer.k1=1.5"]),
}


def once(make, sets: list[str], session: Session | None = None) -> tuple:
    cap = Capture()
    run_scenario(make(), None, [cap], sets=sets, session=session)
    return cap.run()


@pytest.mark.parametrize("case", CASES)
def test_a_reset_instance_reproduces_a_fresh_one_bit_for_bit(case):
    make, p, q = CASES[case]
    fresh_p, fresh_q = once(make, p), once(make, q)
    assert fresh_p[0] == RunStatus.COMPLETED, fresh_p[1]
    assert fresh_p[4] != fresh_q[4]  # the parameters matter
    n = len(make().instances)
    with Session() as session:
        assert once(make, q, session) == fresh_q
        assert once(make, p, session) == fresh_p  # Q's values gone: P's and the start values again
        assert once(make, q, session) == fresh_q
        assert (session.loaded, session.reused, len(session)) == (n, 2 * n, n)
    assert len(session) == 0


def test_a_run_after_one_that_diverged_equals_a_fresh_run():
    make = file("t1-sine-ii", 2.0)
    fresh = once(make, [])
    with Session() as session:
        bad = once(make, ["observer.gamma2=1e300"], session)
        assert bad[0] == RunStatus.DIVERGED, bad[1]
        assert once(make, [], session) == fresh
        assert session.reused == 4


def test_a_run_after_one_that_was_interrupted_equals_a_fresh_run():
    """The first run is stopped after its first 0.1 s batch, as Ctrl-C stops it."""
    make = file("t2-tracking-ii", 2.0)
    fresh = once(make, [])
    with Session() as session:

        class Stop(Capture):
            def samples(self, times_ns, values):
                super().samples(times_ns, values)
                master._stop[0] = True

        stop = Stop()
        master = Master(make(), [stop], batch_ns=100_000_000, session=session)
        assert master.run().status == RunStatus.INTERRUPTED
        assert 0 < len(np.concatenate(stop.times)) < 2001
        assert once(make, [], session) == fresh
        assert session.reused == 5


def test_model_exchange_that_terminated_runs_again_as_new():
    """Stair (ME) asks to stop at t = 9 s: the reset instance runs to 9 s again, as a new one."""
    if not REF.is_dir():
        pytest.skip(f"the FMI Reference FMUs are not at {REF}")

    def make():
        return sc.from_dict(
            {
                "name": "stair",
                "stop_time": 12.0,
                "step": 0.001,
                "instances": {"stair": {"fmu": str(REF / "fmi3" / "Stair.fmu"), "interface": "model-exchange"}},
            }
        )

    fresh = once(make, [])
    assert fresh[0] == RunStatus.TERMINATED and fresh[3][0] == 9001
    with Session() as session:
        assert once(make, [], session) == fresh
        assert once(make, [], session) == fresh
        assert session.reused == 1


def test_a_slave_that_cannot_be_reset_is_replaced_by_a_new_one(monkeypatch):
    make = file("t1-sine-ii", 1.0)
    fresh = once(make, [])
    with Session() as session:
        once(make, [], session)
        from orchestrator.cosim.slaves.fmi2 import Fmi2Slave

        def refuse(self):
            raise RuntimeError("fmi2Reset failed")

        monkeypatch.setattr(Fmi2Slave, "reset", refuse)
        assert once(make, [], session) == fresh
        assert (session.loaded, session.reused) == (8, 0)


def test_an_instance_from_another_fmu_is_not_reused():
    """The same instance names with FMI 3.0 FMUs: new instances, not the FMI 2.0 ones reset
    (those are freed: one kept slave per instance name)."""
    with Session() as session:
        once(file("t1-sine-ii", 0.5), [], session)
        fresh3 = once(file("t1-sine-ii", 0.5, fmi=3), [])
        assert once(file("t1-sine-ii", 0.5, fmi=3), [], session) == fresh3
        assert (session.loaded, session.reused, len(session)) == (8, 0, 4)
        assert once(file("t1-sine-ii", 0.5, fmi=3), [], session) == fresh3
        assert (session.loaded, session.reused, len(session)) == (8, 4, 4)


def test_a_kept_bound_plan_makes_each_runs_own_transfers(monkeypatch):
    """A session keeps the bound plan and bus of a layout (``System.bound``): runs that differ in the
    noise seed, the stop time and a connection's factor, offset, noise and quantum, in one session,
    each equal a run with fresh instances bit for bit, on the one bus the first run bound."""
    from orchestrator.cosim.run import algorithm

    def make(seed: int, stop: float, factor: float, noise: float, quantum: float):
        def scenario():
            s = file("t2-tracking-ii", stop)()
            s.seed = seed
            c = next(c for c in s.connections if c.target[0] == "observer")
            c.factor, c.offset, c.noise_variance, c.quantum = factor, 1e-3 * factor, noise, quantum
            return s

        return scenario

    variants = [(1, 1.0, 1.0, 1e-6, 0.0), (2, 0.7, 1.01, 1e-6, 1e-4), (1, 1.0, 1.0, 1e-6, 0.0), (3, 1.2, 1.0, 0.0, 0.0)]
    fresh = [once(make(*v), []) for v in variants]
    assert fresh[0] == fresh[2] and len({f[4] for f in fresh}) == 3
    buses = []
    init = algorithm.Algorithm.__init__

    def keeping(self, *args, **kwargs):
        init(self, *args, **kwargs)
        buses.append(id(self.bus))

    monkeypatch.setattr(algorithm.Algorithm, "__init__", keeping)
    with Session() as session:
        assert [once(make(*v), [], session) for v in variants] == fresh
    assert len(set(buses)) == 1  # one bus bound, kept and zeroed for every later run


def test_a_session_checks_every_runs_own_parameter_values():
    """The values a slave was given are checked once per session (``System._parameters``), by what
    was given: other values are checked again, and a wrong one is an error as without a session."""
    from orchestrator.errors import UserError

    make = file("t1-sine-ii", 0.2)
    with Session() as session:
        assert once(make, ["observer.k1=2"], session)[0] == RunStatus.COMPLETED
        assert once(make, ["observer.k1=2"], session) == once(make, ["observer.k1=2"])
        for bad in ("observer.k1=true", "observer.k1=[1.0, 2.0]"):
            with pytest.raises(UserError, match="observer.parameters.k1"):
                once(make, [bad], session)
            with pytest.raises(UserError, match="observer.parameters.k1"):
                once(make, [bad])
        assert once(make, ["observer.k1=3"], session) == once(make, ["observer.k1=3"])


def test_a_session_records_and_checks_what_each_run_asks_for():
    """A session keeps the recorded values and the checked connections per layout, by what a run
    asks for (``System._planned``): runs recording everything and less, alternated in one session,
    each equal a run without one, and a run asking for a value that does not exist is an error."""
    from orchestrator.errors import UserError

    def make(record):
        def scenario():
            s = file("t1-sine-ii", 0.2)()
            s.record = record
            return s

        return scenario

    few = {"plant": ["x1"], "observer": ["x2_hat"]}
    alone = {key: once(make(record), []) for key, record in (("all", None), ("few", few))}
    assert alone["all"][3] != alone["few"][3]  # what is recorded matters
    with Session() as session:
        for key, record in (("all", None), ("few", few), ("all", None), ("few", few)):
            assert once(make(record), [], session) == alone[key]
        with pytest.raises(UserError, match="record.observer"):
            once(make({"observer": ["x2_hat", "nosuch"]}), [], session)
        assert len(session.layouts) == 2


def test_a_sweep_worker_reuses_its_instances_with_the_rows_of_new_ones():
    """run_point keeps a session per thread and scenario: rows equal those of new instances."""
    import threading

    from orchestrator.sweeps import worker
    from orchestrator.sweeps.points import Point

    scoring = worker.Scoring((0.5, 1.0), 0.5, ("rms_speed_error", "final_theta1_error"))
    make = file("t1-sine-ii", 1.0)

    def rows(fresh: bool) -> list[dict]:
        out = []
        for seed in (1, 2, 1):
            s = make()
            sc.apply_overrides(s, sets=["sensor.noise_variance=1e-6", f"sensor.seed={seed}"])
            row = worker.run_point(s, Point(f"r{seed}", "a", seed, {}, seed), scoring, fresh=fresh).row
            out.append({k: v for k, v in row.items() if k != "wall_s"})
        return out

    got: dict = {}

    def in_worker() -> None:  # a thread of its own, as a Dask worker's
        got["reused"], got["session"] = rows(False), worker.session_for(make())

    thread = threading.Thread(target=in_worker)
    thread.start()
    thread.join()
    new = rows(True)
    assert got["reused"] == new and new[0] == new[2] and new[0] != new[1]
    assert (got["session"].loaded, got["session"].reused) == (4, 8)
    got["session"].close()


def test_a_finished_run_leaves_nothing_for_the_garbage_collector():
    """A run's master, system, algorithm and bindings are freed when it ends, by reference counting:
    in a sweep's worker, a cycle through them (230 objects a run) made the collector run every few
    runs, and a full collection of the worker's objects every few hundred (0.24 ms a run)."""
    import gc

    s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    sc.apply_overrides(s, stop_time=0.05)
    session = Session()
    Master(s, [Capture()], session=session).run()  # the session's slaves are made: they stay
    gc.collect()
    gc.disable()
    try:
        gc.set_debug(gc.DEBUG_SAVEALL)
        for _ in range(3):
            assert Master(s, [Capture()], session=session).run().status == RunStatus.COMPLETED
        gc.collect()
        left = [type(o).__qualname__ for o in gc.garbage]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()
        session.close()
    # what is left: ctypes array types made again after the collection above, each a cycle of its own
    assert set(left) <= {"PyCArrayType", "StgDict", "getset_descriptor", "tuple"}, sorted(set(left))
