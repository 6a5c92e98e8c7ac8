"""Parallel stepping (scenario ``threads``): the speed-up of 2 threads against 1, and its break-even.

In one process, each figure the fastest of ``--repeat`` runs, threads = 1 and 2 alternated, the
rows of both checked bit for bit (a SHA-256 of every batch), no log:

* the machine's own ceiling: two threads of a multiply-add loop against the same loops in turn
  (a C program compiled here with ``cc``): on a shared machine the other load caps any speed-up;
* copies of T2's closed loop (benchmarks/scale.py, FMUs of 0.1-0.5 us a step): the cheap side;
* a ring of 8 busy FMUs (benchmarks/busy_fmu.c) swept over their cost per step (1 ... 100 us,
  its ``work`` calibrated here), to find the cost where 2 threads start to pay;
* third-party FMUs of the corpus at a step size where a doStep costs tens of us, when present.

    .venv/bin/python -m benchmarks.threads [--repeat 5] [--points 1000] [--spin 50]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

from benchmarks import busy_fmu
from benchmarks.scale import generated
from orchestrator.cosim.run import kernel
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.paths import ROOT

CORPUS = ROOT.parent / "shared" / "third-party-fmus"
THIRD_PARTY = [  # (label, file under the corpus, step in s)
    (
        "Hopsan UQ interface (FMI 2.0)",
        "OpenModelica+OMSimulator/testsuite/tests/resources/acvs_compositeModel/resources/FMU_UQ_interface.fmu",
        0.02,
    ),
    (
        "Hopsan UQ interface (FMI 2.0)",
        "OpenModelica+OMSimulator/testsuite/tests/resources/acvs_compositeModel/resources/FMU_UQ_interface.fmu",
        0.05,
    ),
    (
        "MWORKS CoupledClutches (FMI 2.0)",
        "TongYuan-MC+fmus/MWORKS.Sysplorer2025b/2.0/cs/linux64/CoupledClutches/CoupledClutches.fmu",
        0.2,
    ),
]
COSTS_US = (1, 2, 5, 10, 20, 50, 100)  # the busy FMUs' cost per step swept
_CEILING = r"""
#include <pthread.h>
#include <stdio.h>
#include <time.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + t.tv_nsec * 1e-9; }
static void *spin(void *a) {
    volatile double x = 1;
    for (long i = 0; i < 20000000; i++) x = x * 0.9999999 + 1e-9;
    return a;
}
int main(void) {
    double best = 0;
    for (int r = 0; r < 3; r++) {
        double t0 = now(); spin(0); spin(0); double t1 = now();
        pthread_t a; pthread_create(&a, 0, spin, 0); spin(0); pthread_join(a, 0); double t2 = now();
        if ((t1 - t0) / (t2 - t1) > best) best = (t1 - t0) / (t2 - t1);
    }
    printf("%.3f\n", best);
}
"""


class Digest(Observer):
    """A SHA-256 of every batch (times and values), to compare runs bit for bit."""

    def begin(self, info):
        self.h = hashlib.sha256()

    def samples(self, times_ns, values):
        self.h.update(times_ns.tobytes())
        self.h.update(values.tobytes())

    def end(self, result):
        self.hex = self.h.hexdigest()


def ceiling(tmp: Path) -> float:
    """The speed-up two threads of plain C get on this machine now."""
    source, exe = tmp / "ceiling.c", tmp / "ceiling"
    if not exe.exists():
        source.write_text(_CEILING)
        subprocess.run(["cc", "-O2", "-pthread", str(source), "-o", str(exe)], check=True)
    return float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)


def timed(path: Path, repeat: int) -> tuple[float, float, bool]:
    """(fastest wall seconds on 1 thread, on 2, the same bits) of a scenario file."""
    best, digests = {1: float("inf"), 2: float("inf")}, {1: set(), 2: set()}
    for _ in range(repeat):
        for threads in (1, 2):
            s = sc.load(path)
            s.threads = threads
            digest = Digest()
            result = run(s, [digest])
            assert result.completed, result.message
            best[threads] = min(best[threads], result.wall_seconds)
            digests[threads].add(digest.hex)
    return best[1], best[2], len(digests[1] | digests[2]) == 1


def ring(folder: Path, fmu: Path, n: int, work: int, points: int) -> Path:
    """``n`` busy FMUs in a ring (b_i.y -> b_i+1.u), ``work`` multiply-adds a step each."""
    lines = [f"stop_time = {points / 1000!r}", "step = 0.001", "connections = ["]
    lines += [f'  "b{i}.y -> b{(i + 1) % n}.u",' for i in range(n)] + ["]"]
    for i in range(n):
        lines += [f"[instances.b{i}]", f'fmu = "{fmu}"', f"parameters = {{ work = {work}, a = {0.999 - 1e-4 * i!r} }}"]
    path = folder / f"ring-{n}-{work}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def copies(folder: Path, fmu: Path, step: float, n: int, points: int) -> Path:
    lines = [f"stop_time = {round(points * step, 9)!r}", f"step = {step!r}"]
    for i in range(n):
        lines += [f"[instances.m{i}]", f'fmu = "{fmu}"', 'interface = "co-simulation"']
    path = folder / f"copies-{fmu.stem}-{step}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def row(label: str, one: float, two: float, same: bool, per_step_us: float, tmp: Path) -> None:
    print(
        f"  {label:44s} {per_step_us:7.1f}  {one:8.4f}  {two:8.4f}  {one / two:6.2f}  {ceiling(tmp):7.2f}  "
        f"{'same' if same else 'DIFFER'}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--points", type=int, default=1000, help="communication points per run (busy ring)")
    parser.add_argument("--spin", type=int, default=kernel.SPIN, help="pause iterations at the barrier before sleeping")
    args = parser.parse_args()
    kernel.SPIN = args.spin
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
        print(f"{os.cpu_count()} CPUs, spin {kernel.SPIN}; {load}")
        print(f"  {'system':44s} {'us/step':>7s}  {'1 thread':>8s}  {'2 threads':>8s}  {'x':>6s}  ceiling  bits")
        for k in (2, 20):
            one, two, same = timed(generated(k, 2.0, tmp), args.repeat)
            row(f"T2 copies: {5 * k} FMUs, 2000 points", one, two, same, one / (5 * k * 2000) * 1e6, tmp)
        fmu = busy_fmu.build(tmp)
        n, probe = 8, 20_000
        base, _, _ = timed(ring(tmp, fmu, n, 0, args.points), 2)
        full, _, _ = timed(ring(tmp, fmu, n, probe, args.points), 2)
        us_per_work = (full - base) / (n * args.points) * 1e6 / probe
        for cost in COSTS_US:
            work = max(1, round(cost / us_per_work))
            one, two, same = timed(ring(tmp, fmu, n, work, args.points), args.repeat)
            row(f"busy ring: {n} FMUs, {args.points} points", one, two, same, one / (n * args.points) * 1e6, tmp)
        for label, file, step in THIRD_PARTY:
            if (CORPUS / file).exists():
                one, two, same = timed(copies(tmp, CORPUS / file, step, 4, 300), args.repeat)
                row(f"{label} x4, h={step}", one, two, same, one / (4 * 300) * 1e6, tmp)
    print(
        "us/step: wall time on 1 thread per FMU step (master's share included); x: 1 thread / 2 threads;\n"
        "ceiling: two threads of plain C against one, measured right after the row (other load caps x)"
    )


if __name__ == "__main__":
    main()
