"""The master's cost against the size of the system: copies of T2's closed loop, side by side.

A generated scenario holds ``k`` independent copies of t2-tracking-ii's five FMUs and eleven
connections (40 to 800 instances). For each size, in a process of its own (for its peak RSS):
loading and instantiating, the master's stepping with and without the MCAP log (the kernel),
and the plain C loop (``benchmarks/c_loop.c``) over the same system, whose rows are checked
against the master's bit for bit. Costs are per chain-step (one copy, one communication point)
so that a flat master prints the same number at every size.

    .venv/bin/python -m benchmarks.scale [--sizes 40 200 800] [--stop-time 1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

from benchmarks.master_speed import Bits, c_loop, c_run, plan
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import SCENARIO_DIR

CHAIN = SCENARIO_DIR / "t2-tracking-ii.toml"


def generated(copies: int, stop_time: float, folder: Path) -> Path:
    """A scenario file of ``copies`` independent copies of T2's closed loop."""
    base = tomllib.loads(CHAIN.read_text())
    lines = [
        'name = "scale"',
        f"stop_time = {stop_time!r}",
        f"step = {base['step']!r}",
        "connections = [",
    ]
    for k in range(copies):
        for c in base["connections"]:
            src, dst = (side.strip() for side in c.split("->"))
            lines.append(f'    "c{k}_{src} -> c{k}_{dst}",')
    lines.append("]")
    for k in range(copies):
        for name, inst in base["instances"].items():
            lines.append(f"[instances.c{k}_{name}]")
            lines.append(f'model = "{inst["model"]}"')
            params = ", ".join(f"{key} = {value!r}" for key, value in inst.get("parameters", {}).items())
            if params:
                lines.append(f"parameters = {{ {params} }}")
    path = folder / f"scale-{copies}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def one_size(copies: int, stop_time: float, repeat: int) -> dict:
    """Every figure of one size (run in a process of its own)."""
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        path = generated(copies, stop_time, tmp)
        s = sc.load(path)
        exe, text = c_loop(tmp), plan(s)
        bare, full, load, c = [], [], [], []
        same = True
        for _ in range(repeat):
            bits = Bits()
            start = time.perf_counter()
            result = run(sc.load(path), [bits])
            whole = time.perf_counter() - start
            assert result.completed, result.message
            bare.append(result.wall_seconds)
            load.append(whole - result.wall_seconds)
            result = run(sc.load(path), [McapRecorder(tmp / "scale.mcap")])
            assert result.completed, result.message
            full.append(result.wall_seconds)
            seconds, xor = c_run(exe, text)
            c.append(seconds)
            same = same and xor == format(int(bits.xor), "016x")
        chain_steps = copies * s.n_steps
        return {
            "instances": 5 * copies,
            "connections": 11 * copies,
            "load_s": min(load),
            "c_ns": min(c) / chain_steps * 1e9,
            "bare_ns": min(bare) / chain_steps * 1e9,
            "full_ns": min(full) / chain_steps * 1e9,
            "same_bits": same,
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[40, 200, 800], help="instances (multiples of 5)")
    parser.add_argument("--stop-time", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if any(size < 5 or size % 5 for size in args.sizes):
        parser.error(f"--sizes: multiples of 5 instances (copies of T2's 5 FMUs), got {args.sizes}")
    if not 0 < args.stop_time < 1e6 or args.repeat < 1:
        parser.error("--stop-time: between 0 and 1e6 s; --repeat: at least 1")
    if args.one:
        print(json.dumps(one_size(args.one, args.stop_time, args.repeat)))
        return
    rows = []
    for size in args.sizes:
        out = subprocess.run(
            [sys.executable, "-m", "benchmarks.scale", "--one", str(size // 5)]
            + ["--stop-time", str(args.stop_time), "--repeat", str(args.repeat)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        rows.append(json.loads(out.splitlines()[-1]))
        print(f"  {size} instances measured", file=sys.stderr)
    first = rows[0]
    print("instances  connections  load (s)  C loop  master bare  master full  bare/C  full/first  RSS (MB)  bits")
    for r in rows:
        print(
            f"{r['instances']:9d}  {r['connections']:11d}  {r['load_s']:8.3f}  {r['c_ns']:6.0f}  "
            f"{r['bare_ns']:11.0f}  {r['full_ns']:11.0f}  {r['bare_ns'] / r['c_ns']:6.2f}  "
            f"{r['full_ns'] / first['full_ns']:10.2f}  {r['rss_mb']:8.0f}  {'same' if r['same_bits'] else 'DIFFER'}"
        )
    print("costs in ns per chain-step (one copy of T2's loop, one communication point)")


if __name__ == "__main__":
    main()
