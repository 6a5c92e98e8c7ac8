"""Speed of the master on 60 s of t2-tracking-ii at 1 ms (5 FMI 2.0 FMUs), against a plain C loop.

Measured in one run, on the same FMUs:

* the plain C loop (``benchmarks/c_loop.c``, compiled here with the system ``cc``): dlopen the
  five FMU binaries, the master's ordered exchange (same calls, value references, copies),
  every exchanged value copied to a row buffer, no file; timed from setupExperiment to the
  last step;
* our master with full MCAP logging and without observers, on the stepping kernel (with the
  recorder taking a batch while the kernel steps the next on its thread, and batch after
  batch) and on the Python loop (``FRICTWIN_KERNEL=0``); timed as ``Result.wall_seconds`` (initialisation, loop,
  observers; loading the FMUs is not in it, as it is not in the C loop's), and the whole
  ``run()`` call beside it;
* the whole ``frictwin run`` command (process start, imports, FMU loading, the full log);
* libcosim (libcosimpy) and Ecos (ecospy) without observers, when installed, on the scenario
  exported as SSP 1.0 (stepping only, after loading and initialisation). Both couple Jacobi,
  under which T2's loop diverges at t = 1.096 s (in our master too: the observer's integrator
  fails), so they run 40 s of t1-sine-ii (4 FMUs, stable under Jacobi) beside our master's
  Jacobi run of it, without logging.

The kernel's rows are checked against the C loop's, bit for bit (an XOR of every value).
Every figure is the fastest of ``--repeat`` runs (the machine is shared: the fastest is the
least disturbed); the median is printed beside it.

    .venv/bin/python -m benchmarks.master_speed [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from orchestrator.cosim.run import kernel
from orchestrator.cosim.run import loop as execution
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.cosim.run.system import FLOAT64, System
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import ROOT, SCENARIO_DIR

SCENARIO = SCENARIO_DIR / "t2-tracking-ii.toml"
ENGINE_SCENARIO = SCENARIO_DIR / "t1-sine-ii.toml"  # stable under Jacobi coupling
HERE = Path(__file__).parent
TARGETS = {"full": 2.5, "bare": 1.3, "command": 0.5}  # the issue's: ratios to the C loop, seconds


def plan(s: sc.Scenario) -> str:
    """The C loop's input (c_loop.c): the FMUs, parameters and the master's ordered plan."""
    system = System(s)
    try:
        system.bind(system.ordered_plan, 1)
        names = list(system.slaves)
        lines = [f"instances {len(names)}"]
        params = []
        for i, (name, slave) in enumerate(system.slaves.items()):
            ident = slave.md.coSimulation.modelIdentifier
            binary = Path(slave.unzipdir, "binaries", "linux64", f"{ident}.so")
            lines.append(f"{binary} {ident} {slave.md.guid} {Path(slave.unzipdir, 'resources').as_uri()} {name}")
            for key, value in system.start_values(name).items():
                var = slave.variables[key]
                kind = {"Float64": "R", "Int32": "I", "Enumeration": "I", "Boolean": "B"}[var.type]
                params.append(f"{i} {kind} {var.vr} {float(value)!r}")
        lines += [
            f"params {len(params)}",
            *params,
            f"bus {len(system.slot) and max(system.slot.values()) + 1}",
            f"steps {s.n_steps} {s.step_ns}",
            f"actions {len(system.ordered_plan)}",
        ]
        for a in system.ordered_plan:
            assert a.type == FLOAT64 and not a.special, "the C loop copies Float64 values only"
            vrs = [a.slave.variables[n].vr for n in a.names]
            pairs = " ".join(f"{src} {dst}" for src, dst in a.plain)
            lines.append(
                f"{a.kind} {names.index(a.slave.name)} {len(vrs)} {' '.join(map(str, vrs))} "
                f"{a.slots[0]} {len(a.plain)} {pairs}"
            )
        return "\n".join(lines) + "\n"
    finally:
        system.close()


def best(times: list[float]) -> tuple[float, float]:
    """(fastest, median)."""
    return min(times), statistics.median(times)


def c_loop(tmp: Path) -> Path:
    """c_loop.c compiled with the system's cc."""
    exe = tmp / "c_loop"
    subprocess.run(["cc", "-O2", "-o", str(exe), str(HERE / "c_loop.c"), "-ldl"], check=True)
    return exe


def c_run(exe: Path, text: str) -> tuple[float, str]:
    """One run of the C loop: (seconds, the XOR of its rows)."""
    seconds, bits = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout.split()
    return float(seconds), bits


class Bits(Observer):
    """An observer: the XOR of the bits of every recorded row, each value's times (2 slot + 1)
    modulo 2^64 (as c_loop.c prints it: equal values in other slots do not cancel)."""

    def begin(self, info):
        self.xor = np.uint64(0)

    def samples(self, times_ns, values):
        bits = np.ascontiguousarray(values).view(np.uint64)
        weights = 2 * np.arange(bits.shape[1], dtype=np.uint64) + np.uint64(1)
        self.xor ^= np.bitwise_xor.reduce(bits * weights, axis=None)

    def end(self, result):
        pass


def master(
    tmp: Path,
    record: bool,
    on_kernel: bool,
    path: Path = SCENARIO,
    coupling: str | None = None,
    overlap: bool = True,
    encoding: str = "json",
) -> tuple[float, float]:
    """One run: (Result.wall_seconds, the whole run() call); ``overlap``: the kernel steps on its
    thread while the recorder takes the last batch (else batch after batch)."""
    kernel.ENABLED[0], execution.OVERLAP[0] = on_kernel, overlap
    try:
        s = sc.load(path)
        s.coupling = coupling or s.coupling
        start = time.perf_counter()
        result = run(s, [McapRecorder(tmp / "ours.mcap", encoding=encoding)] if record else [])
        whole = time.perf_counter() - start
    finally:
        kernel.ENABLED[0] = execution.OVERLAP[0] = True
    assert result.completed, result.message
    return result.wall_seconds, whole


def command(tmp: Path) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(SCENARIO), "-o", str(tmp / "cli.mcap")],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    return time.perf_counter() - start


_ENGINES = {
    "libcosim": """
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
import time
log_output_level(CosimLogLevel.FATAL)
execution = CosimExecution.from_ssp_file(ssp_path={ssp!r})
clock = time.perf_counter()
assert execution.simulate_until(target_time=40 * 10**9)
print(time.perf_counter() - clock)
""",
    "Ecos": """
from ecospy import EcosLib, EcosSimulation
import time
EcosLib.set_log_level("warn")
sim = EcosSimulation(ssp_path={ssp!r}, step_size=0.001)
assert sim.init(parameter_set="params")
clock = time.perf_counter()
sim.step(40000)
print(time.perf_counter() - clock)
sim.terminate()
""",
}


def engine(name: str, ssp: Path, repeat: int) -> tuple[float, float] | None:
    """An engine's stepping time (fastest, median), in a process of its own; None when it is not
    installed (or fails)."""
    times = []
    for _ in range(repeat):
        done = subprocess.run(
            [sys.executable, "-c", _ENGINES[name].format(ssp=str(ssp))], capture_output=True, text=True, cwd=ROOT
        )
        if done.returncode != 0:
            return None
        times.append(float(done.stdout.split()[-1]))
    return best(times)


def measure(tmp: Path, n: int) -> dict[str, list]:
    """Every configuration ``n`` times, interleaved (a busy spell of the machine hits them alike)."""
    exe, text = c_loop(tmp), plan(sc.load(SCENARIO))
    runs = {
        "c": lambda: c_run(exe, text),
        "full logging, kernel": lambda: master(tmp, True, True),
        "full logging, kernel, batch after batch": lambda: master(tmp, True, True, overlap=False),
        "full logging, kernel, --encoding cdr": lambda: master(tmp, True, True, encoding="cdr"),
        "no logging, kernel": lambda: master(tmp, False, True),
        "full logging, Python loop": lambda: master(tmp, True, False),
        "no logging, Python loop": lambda: master(tmp, False, False),
        "command": lambda: command(tmp),
        "jacobi": lambda: master(tmp, False, True, ENGINE_SCENARIO, "jacobi"),
    }
    master(tmp, True, True)  # warm: the FMU cache, imports
    out: dict[str, list] = {key: [] for key in runs}
    for _ in range(n):
        for key, f in runs.items():
            out[key].append(f())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    n = args.repeat
    tmp = Path(tempfile.mkdtemp(prefix="frictwin-bench-"))
    steps = sc.load(SCENARIO).n_steps
    check = Bits()
    run(sc.load(SCENARIO), [check])
    got = measure(tmp, n)
    c_bits = {bits for _, bits in got["c"]}
    same = c_bits == {f"{int(check.xor):016x}"}
    c = best([t for t, _ in got["c"]])
    ssp = tmp / "t1.ssp"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "orchestrator",
            "export-ssp",
            str(ENGINE_SCENARIO),
            "-o",
            str(ssp),
            "--ssp-version",
            "1.0",
        ],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    engines = {name: engine(name, ssp, n) for name in _ENGINES}

    print(
        f"t2-tracking-ii, 60 s at 1 ms = {steps} steps, 5 FMI 2.0 FMUs; fastest (median) of {n} runs, "
        f"{os.cpu_count()} CPUs; kernel {'built' if kernel.library() else 'NOT BUILT'}"
    )
    print(f"  {'':48s} {'wall s':>15s} {'us/step':>8s} {'x C loop':>9s}")

    def line(label: str, t: tuple[float, float], extra: str = "", base: float = c[0], count: int = steps) -> None:
        print(f"  {label:48s} {t[0]:6.3f} ({t[1]:6.3f}) {t[0] / count * 1e6:8.2f} {t[0] / base:9.2f}  {extra}")

    line("plain C loop (c_loop.c)", c, "the kernel's rows: " + ("the same bits" if same else "DIFFERENT BITS"))
    for label in (
        "full logging, kernel",
        "full logging, kernel, batch after batch",
        "full logging, kernel, --encoding cdr",
        "no logging, kernel",
        "full logging, Python loop",
        "no logging, Python loop",
    ):
        wall, whole = best([r[0] for r in got[label]]), best([r[1] for r in got[label]])
        target = TARGETS["full" if label.startswith("full") else "bare"] if label.endswith("kernel") else None
        line(f"master, {label}", wall, f"whole run() {whole[0]:.3f} s" + (f"; target <= {target}x" if target else ""))
    line("frictwin run, whole command (full log)", best(got["command"]), f"target <= {TARGETS['command']} s")
    jacobi = best([r[0] for r in got["jacobi"]])
    print(
        f"{ENGINE_SCENARIO.stem}, 40 s at 1 ms, 4 FMUs, Jacobi, no logging (the engines' stepping); "
        "ratio to our master's"
    )
    line("master, kernel, Jacobi", jacobi, base=jacobi[0], count=40_000)
    for name, seconds in engines.items():
        if seconds is None:
            print(f"  {name + ', no observer':48s} not installed (or failed)")
        else:
            line(f"{name}, no observer", seconds, base=jacobi[0], count=40_000)


if __name__ == "__main__":
    sys.exit(main())
