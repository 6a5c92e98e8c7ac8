"""Cost per FMI call of an isolated instance (``process = "isolated"``) against the same FMU in process.

In one process: the FMI 2.0 Pendulum opened in process (``loading.open_fmu``) and in a child
process (``isolated.IsolatedSlave``), each initialised, then ``--calls`` of each bound call as
the master makes them: doStep (1 ms), get real (x1, x2, u_applied), set real (u). Then the whole
run of 60 s of t2-tracking-ii at 1 ms (no log) with the plant isolated, against the run in
process on the Python loop and on the kernel; the isolated run's rows are checked equal, bit for
bit, to the in-process ones. Every figure is the fastest of ``--repeat``.

    .venv/bin/python -m benchmarks.isolated [--calls 20000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import ctypes
import time
from dataclasses import replace

import numpy as np

from orchestrator.cosim.run import kernel
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.cosim.slaves.isolated import IsolatedSlave
from orchestrator.cosim.slaves.loading import open_fmu
from orchestrator.paths import SCENARIO_DIR, model_fmu

SCENARIO = SCENARIO_DIR / "t2-tracking-ii.toml"


def _bound(slave):
    slave.instantiate()
    slave.start(0.0, {})
    slave.exit_initialization()
    out, values = (ctypes.c_double * 3)(), (ctypes.c_double * 1)(0.1)
    t, h = ctypes.c_double(0.0), ctypes.c_double(1e-3)
    return {
        "doStep": slave.stepper(t, h),
        "get real (3 values)": slave.getter(["x1", "x2", "u_applied"], out),
        "set real (1 value)": slave.setter(["u"], values),
    }, t


def per_call(calls: int, repeat: int) -> dict[str, tuple[float, float]]:
    """call -> (in-process µs, isolated µs), the fastest of ``repeat`` rounds of ``calls``."""
    path = model_fmu("Pendulum", 2)
    slaves = [open_fmu("plant", path, "bench"), IsolatedSlave("plant", path, "bench")]
    try:
        bound = [_bound(s) for s in slaves]
        out = {}
        for name in bound[0][0]:
            best = []
            for calls_of, t in bound:
                f, args = calls_of[name]
                fastest = float("inf")
                for _ in range(repeat):
                    t0 = time.perf_counter()
                    for _ in range(calls):
                        f(*args)
                        t.value += 1e-3 if name == "doStep" else 0.0
                    fastest = min(fastest, (time.perf_counter() - t0) / calls * 1e6)
                best.append(fastest)
            out[name] = (best[0], best[1])
        return out
    finally:
        for s in slaves:
            s.close()


class _Rows(Observer):
    """Keeps every sample (to check the isolated run's bits)."""

    def begin(self, info) -> None:
        self.blocks = []

    def samples(self, times_ns, values) -> None:
        self.blocks.append(np.array(values))

    def end(self, result) -> None:
        self.rows = np.concatenate(self.blocks)


def whole_runs(repeat: int) -> dict[str, float]:
    base = sc.load(SCENARIO)
    iso = replace(base, instances={**base.instances, "plant": replace(base.instances["plant"], process="isolated")})
    out, rows = {}, {}
    for label, scenario, enabled in (
        ("in process, kernel", base, True),
        ("in process, Python loop", base, False),
        ("plant isolated (Python loop)", iso, True),
    ):
        kernel.ENABLED[0] = enabled
        fastest = float("inf")
        for _ in range(repeat):
            obs = _Rows()
            result = run(scenario, [obs])
            assert result.completed, result.message
            fastest = min(fastest, result.wall_seconds)
        rows[label] = obs.rows
        out[label] = fastest
    kernel.ENABLED[0] = True
    same = all(np.array_equal(r.view(np.uint64), rows["in process, kernel"].view(np.uint64)) for r in rows.values())
    print(f"rows of the three runs equal bit for bit: {same}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"per call, fastest of {args.repeat} x {args.calls} (µs): in process, isolated, ratio")
    for name, (inproc, isolated) in per_call(args.calls, args.repeat).items():
        print(f"  {name:22s} {inproc:8.2f} {isolated:8.2f} {isolated / inproc:8.1f}x")
    print("t2-tracking-ii, 60 s at 1 ms, no log (wall s, fastest):")
    runs = whole_runs(args.repeat)
    for label, seconds in runs.items():
        print(f"  {label:30s} {seconds:7.3f} s  {seconds / runs['in process, kernel']:6.1f}x")


if __name__ == "__main__":
    main()
