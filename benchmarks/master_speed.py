"""Speed of the master on 60 s of t2-tracking-ii at 1 ms with full logging.

Compares with the loop a user would write by hand on the same FMUs (fmpy FMU2Slave
get/set/doStep each step, json.dumps + mcap Writer.add_message per instance), checks both
compute the same trajectory, and breaks our per-step time into FMI calls, recording and
Python overhead.

    .venv/bin/python -m benchmarks.master_speed [--repeat 3]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from mcap.writer import Writer

from orchestrator.cosim import scenario as sc
from orchestrator.cosim.master import run
from orchestrator.cosim.system import SET, System
from orchestrator.logs.reader import read_log
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import FMU_DIR, ROOT, SCENARIO_DIR

SCENARIO = SCENARIO_DIR / "t2-tracking-ii.toml"


def ours(out: Path, record: bool = True) -> float:
    s = sc.load(SCENARIO)
    start = time.perf_counter()
    result = run(s, [McapRecorder(out)] if record else [])
    assert result.completed, result.message
    return time.perf_counter() - start


def command_line(out: Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "orchestrator", "run", str(SCENARIO), "-o", str(out)], check=True,
                   capture_output=True, cwd=ROOT)
    return time.perf_counter() - start


def by_hand(out: Path) -> tuple[float, np.ndarray]:
    """The plain loop: fmpy's high-level calls, json.dumps and Writer.add_message per instance."""
    s = sc.load(SCENARIO)
    start = time.perf_counter()
    fmus, vrs = {}, {}
    for name, inst in s.instances.items():
        path = FMU_DIR / "fmi2" / f"{inst.model}.fmu"
        md = read_model_description(path)
        vrs[name] = {v.name: v.valueReference for v in md.modelVariables}
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=inst.model, instanceName=name)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        for key, value in inst.parameters.items():
            if key == "form":
                f.setInteger([vrs[name][key]], [int(value)])
            else:
                f.setReal([vrs[name][key]], [float(value)])
        f.enterInitializationMode()
        f.exitInitializationMode()
        fmus[name] = f
    plant, ref, sensor, observer, controller = (fmus[n] for n in ("plant", "reference", "sensor", "observer",
                                                                  "controller"))
    v = vrs
    outputs = {"reference": ["xd", "xd_dot", "xd_ddot"], "plant": ["x1", "x2", "u_applied"], "sensor": ["y"],
               "observer": ["x2_hat", "theta1_hat", "theta2_hat"], "controller": ["u"]}
    stream = open(out, "wb")
    writer = Writer(stream)
    writer.start()
    channels = {}
    for name, fields in outputs.items():
        schema = json.dumps({"type": "object", "properties": {f: {"type": "number"} for f in ["t", *fields]}})
        sid = writer.register_schema(name, "jsonschema", schema.encode())
        channels[name] = writer.register_channel(f"/{name}", "json", sid)
    h, n = 1e-3, s.n_steps
    x1s = np.empty(n + 1)
    for k in range(n + 1):
        t = k * h
        x1, x2 = plant.getReal([v["plant"]["x1"], v["plant"]["x2"]])
        xd, xd_dot, xd_ddot = ref.getReal([v["reference"]["xd"], v["reference"]["xd_dot"],
                                           v["reference"]["xd_ddot"]])
        sensor.setReal([v["sensor"]["x"]], [x1])
        [y] = sensor.getReal([v["sensor"]["y"]])
        observer.setReal([v["observer"]["y"]], [y])
        x2_hat, th1, th2 = observer.getReal([v["observer"]["x2_hat"], v["observer"]["theta1_hat"],
                                             v["observer"]["theta2_hat"]])
        c = v["controller"]
        controller.setReal([c["y"], c["x2_hat"], c["theta1_hat"], c["theta2_hat"], c["xd"], c["xd_dot"],
                            c["xd_ddot"]], [y, x2_hat, th1, th2, xd, xd_dot, xd_ddot])
        [u] = controller.getReal([c["u"]])
        plant.setReal([v["plant"]["u"]], [u])
        [u_applied] = plant.getReal([v["plant"]["u_applied"]])
        observer.setReal([v["observer"]["u"]], [u_applied])
        x1s[k] = x1
        stamp = round(t * 1e9)
        values = {"reference": (xd, xd_dot, xd_ddot), "plant": (x1, x2, u_applied), "sensor": (y,),
                  "observer": (x2_hat, th1, th2), "controller": (u,)}
        for name, fields in outputs.items():
            message = {"t": t, **dict(zip(fields, values[name], strict=True))}
            writer.add_message(channels[name], stamp, json.dumps(message).encode(), stamp)
        if k == n:
            break
        for f in fmus.values():
            f.doStep(t, h)
    writer.finish()
    stream.close()
    for f in fmus.values():
        f.terminate()
        f.freeInstance()
    return time.perf_counter() - start, x1s


def fmi_calls_only(steps: int = 20_000) -> tuple[float, int]:
    """Seconds per step spent in the FMI calls of our plan (ctypes + FMU), and calls per step."""
    s = sc.load(SCENARIO)
    system = System(s)
    try:
        bus, _ = system.bind(system.ordered_plan, 1)
        for slave in system.slaves.values():
            slave.start(0.0, s.instances[slave.name].parameters)
        for slave in system.slaves.values():
            slave.exit_initialization()
        calls = [a.call for a in system.ordered_plan]
        t_cell, h_cell = ctypes.c_double(), ctypes.c_double(1e-3)
        steps_calls = [slave.stepper(t_cell, h_cell) for slave in system.slaves.values()]
        for action in system.ordered_plan:  # meaningful inputs for the FMUs
            if action.kind == SET:
                for src, dst in action.plain:
                    bus[dst] = bus[src]
        start = time.perf_counter()
        for k in range(steps):
            for f, args in calls:
                f(*args)
            t_cell.value = k * 1e-3
            for f, args in steps_calls:
                f(*args)
        return (time.perf_counter() - start) / steps, len(calls) + len(steps_calls)
    finally:
        system.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="frictwin-bench-"))
    ours(tmp / "warm.mcap")
    full = statistics.median(ours(tmp / "ours.mcap") for _ in range(args.repeat))
    sim = statistics.median(ours(tmp / "sim.mcap", record=False) for _ in range(args.repeat))
    cli = statistics.median(command_line(tmp / "cli.mcap") for _ in range(args.repeat))
    hand_runs = [by_hand(tmp / "hand.mcap") for _ in range(args.repeat)]
    hand = statistics.median(t for t, _ in hand_runs)
    deviation = float(np.max(np.abs(hand_runs[0][1] - read_log(tmp / "ours.mcap").topic("plant")["x1"])))
    per_call, calls = fmi_calls_only()
    steps = 60_000
    print(f"t2-tracking-ii, 60 s at 1 ms = {steps} steps, 5 FMUs, full logging (5 topics, 300,005 messages)")
    print(f"  frictwin master (run + MCAP)    {full:6.2f} s   ({full / steps * 1e6:5.1f} us/step)")
    print(f"  frictwin run, whole command     {cli:6.2f} s   (process start, imports, FMU loading included)")
    print(f"  plain loop by hand (fmpy+mcap)  {hand:6.2f} s   ({hand / steps * 1e6:5.1f} us/step)")
    print(f"  ratio master / plain loop       {full / hand:6.2f}")
    print(f"  max |plant.x1 ours - by hand|   {deviation:.2g} rad (t = k h in floating point by hand)")
    print("per-step breakdown of the master:")
    print(f"  FMI calls ({calls} per step: ctypes + model code)  {per_call * 1e6:5.1f} us")
    print(f"  Python overhead (transfers, bus copy, loop)    {(sim / steps - per_call) * 1e6:5.1f} us")
    print(f"  recording (JSON, chunking, zstd, writes)       {(full - sim) / steps * 1e6:5.1f} us")
    print(f"  (run without recording: {sim:.2f} s, including setup)")


if __name__ == "__main__":
    sys.exit(main())
