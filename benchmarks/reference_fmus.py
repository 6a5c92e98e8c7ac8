"""The FMI Reference FMUs through ``frictwin run``, against fmpy and the FMUs' own results.

Every model in ``../shared/reference-fmus`` (FMI 2.0 and 3.0) runs through the command line at
1 ms communication steps, once per interface: co-simulation, and model exchange once
``orchestrator.cosim.me_slave`` exists (the rows say "not yet" before). Each recorded output is
compared with ``fmpy.simulate_fmu`` at the same step (and the same tolerance for model
exchange) and with the repository's ``<Model>_out.csv`` at its sample times (the right limit
at an event): max |a - b| / max |b| per signal, the largest over the model's outputs. Logs are
read with the mcap library and ``json`` alone. Prints a Markdown table:

    .venv/bin/python -m benchmarks.reference_fmus [--dir ../shared/reference-fmus]
"""

from __future__ import annotations

import argparse
import base64
import csv
import importlib.util
import json
import math
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.paths import ROOT

REFERENCE_DIR = ROOT.parent / "shared" / "reference-fmus"
STEP = 1e-3
ME_TOLERANCE = 1e-8
#: model -> stop time [s]: the FMU's default experiment (Roberts: 10 s of its 1e8 s)
STOP_TIMES = {"BouncingBall": 3.0, "Dahlquist": 10.0, "Feedthrough": 2.0, "Resource": 1.0, "Roberts": 10.0,
              "Stair": 10.0, "StateSpace": 10.0, "VanDerPol": 20.0, "Clocks": 10.0}
INTERFACES = ("co-simulation", "model-exchange")


def fmu_path(model: str, fmi: int, root: Path = REFERENCE_DIR) -> Path:
    return root / f"fmi{fmi}" / f"{model}.fmu"


def models(root: Path = REFERENCE_DIR) -> list[tuple[str, int]]:
    """(model, FMI version) of every Reference FMU there, FMI 2.0 first."""
    return [(p.stem, fmi) for fmi in (2, 3) for p in sorted((root / f"fmi{fmi}").glob("*.fmu"))]


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return json.dumps(value) if isinstance(value, str) else repr(value)


def scenario(path: Path, stop: float, interface: str | None = None, tolerance: float | None = None,
             parameters: dict | None = None, record: list[str] | None = None, name: str = "m") -> str:
    """A one-instance scenario for the FMU at ``path``."""
    lines = [f"stop_time = {stop!r}", f"step = {STEP!r}", f"[instances.{name}]", f"fmu = {json.dumps(str(path))}"]
    if interface:
        lines.append(f"interface = {json.dumps(interface)}")
    if tolerance is not None:
        lines.append(f"tolerance = {tolerance!r}")
    if parameters:
        lines.append("parameters = { " + ", ".join(f"{json.dumps(k)} = {toml_value(v)}"
                                                    for k, v in parameters.items()) + " }")
    if record is not None:
        lines += ["[record]", f"{name} = [{', '.join(json.dumps(r) for r in record)}]"]
    return "\n".join(lines) + "\n"


@dataclass
class Run:
    """A ``frictwin run`` and what its log holds (read with mcap and json alone)."""

    returncode: int
    stdout: str
    stderr: str
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[str, dict] = field(default_factory=dict)  # topic -> jsonschema
    times_ns: dict[str, np.ndarray] = field(default_factory=dict)
    messages: dict[str, list[dict]] = field(default_factory=dict)  # topic -> decoded messages

    @property
    def status(self) -> str:
        return self.metadata.get("frictwin.result", {}).get("status", "")

    def values(self, field_name: str, topic: str = "/m") -> list:
        return [m[field_name] for m in self.messages[topic]]


def frictwin_run(text: str, directory: Path, *options: str) -> Run:
    """Write the scenario, run it with ``python -m orchestrator run``, read the log back."""
    directory.mkdir(parents=True, exist_ok=True)
    path, log = directory / "scenario.toml", directory / "run.mcap"
    path.write_text(text)
    log.unlink(missing_ok=True)
    proc = subprocess.run([sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(log), *options],
                          capture_output=True, text=True, cwd=ROOT)
    run = Run(proc.returncode, proc.stdout, proc.stderr)
    if log.exists():
        read_mcap(log, run)
    return run


def read_mcap(path: Path, run: Run) -> Run:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        for channel in summary.channels.values():
            run.schemas[channel.topic] = json.loads(summary.schemas[channel.schema_id].data)
        run.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        stamps: dict[str, list[int]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            stamps.setdefault(channel.topic, []).append(message.log_time)
            run.messages.setdefault(channel.topic, []).append(json.loads(message.data))
    run.times_ns = {k: np.array(v, dtype=np.int64) for k, v in stamps.items()}
    return run


def fmpy_run(path: Path, stop: float, interface: str = "co-simulation", start_values: dict | None = None):
    """fmpy's own simulation at the same communication step (model exchange: at ME_TOLERANCE)."""
    from fmpy import simulate_fmu

    kind = "CoSimulation" if interface == "co-simulation" else "ModelExchange"
    extra = {} if kind == "CoSimulation" else {"relative_tolerance": ME_TOLERANCE}
    return simulate_fmu(str(path), fmi_type=kind, start_time=0.0, stop_time=stop, output_interval=STEP,
                        start_values=start_values or {}, **extra)


def reference_csv(model: str, root: Path = REFERENCE_DIR) -> tuple[np.ndarray, dict[str, list]]:
    """The repository's results: (times, columns of raw texts), the right limit kept at an event."""
    with open(root / f"{model}_out.csv", newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    kept = [r for i, r in enumerate(body) if i + 1 == len(body) or float(body[i + 1][0]) != float(r[0])]
    times = np.array([float(r[0]) for r in kept])
    return times, {name: [r[j] for r in kept] for j, name in enumerate(header) if j}


def reference_value(text: str, schema: dict):
    """A CSV cell as the log's JSON value of that property (Binary: hex in the CSV, base64 in logs)."""
    kind = schema.get("type")
    if kind == "array":
        return [float(x) for x in text.split()]
    if kind == "boolean":
        return text == "true"
    if kind == "string":
        return base64.b64encode(bytes.fromhex(text)).decode() if schema.get("contentEncoding") else text
    return int(text) if kind == "integer" else float(text)


def relative(ours, theirs) -> float:
    """max |a - b| / max |b| over a signal (arrays: over every element); 0 for equal non-numbers,
    inf when they differ."""
    a, b = np.asarray(ours), np.asarray(theirs)
    if a.dtype.kind not in "fiub" or b.dtype.kind not in "fiub":
        return 0.0 if list(ours) == list(theirs) else math.inf
    if a.shape != b.shape:
        return math.inf
    a, b = a.astype(np.float64), b.astype(np.float64)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    diff = float(np.max(np.abs(a - b))) if a.size else 0.0
    return diff / scale if scale > 0 else (0.0 if diff == 0 else math.inf)


def against_fmpy(run: Run, result, topic: str = "/m") -> dict[str, float]:
    """Per recorded output that fmpy records too: the relative difference, rows aligned by time
    (fmpy's model exchange results repeat an event's time: the right limit, the later row, is kept)."""
    ours = run.times_ns[topic]
    rows = {round(t * 1e9): i for i, t in enumerate(result["time"])}  # later rows win
    index = [rows.get(int(t)) for t in ours]
    if None in index or not np.allclose(result["time"][index], ours / 1e9, rtol=0, atol=1e-9):
        return {"(time points)": math.inf}
    return {name: relative(run.values(name, topic), result[name][index].tolist())
            for name in result.dtype.names if name != "time" and name in run.messages[topic][0]}


def against_csv(run: Run, model: str, root: Path = REFERENCE_DIR, topic: str = "/m") -> dict[str, float]:
    """Per output in the reference CSV: the relative difference at the CSV's times in our run."""
    times, columns = reference_csv(model, root)
    ours = {round(t): i for i, t in enumerate(run.times_ns[topic] / 1e6)}  # ms -> row
    rows = [(i, ours.get(round(t * 1e3))) for i, t in enumerate(times) if abs(t * 1e3 - round(t * 1e3)) < 1e-6]
    rows = [(i, j) for i, j in rows if j is not None]
    props = run.schemas[topic]["properties"]
    out = {}
    for name, texts in columns.items():
        if name not in props:
            continue
        mine = [run.messages[topic][j][name] for _, j in rows]
        out[name] = relative(mine, [reference_value(texts[i], props[name]) for i, _ in rows])
    return out


def model_exchange_available() -> bool:
    return importlib.util.find_spec("orchestrator.cosim.me_slave") is not None


@dataclass
class Row:
    model: str
    fmi: int
    interface: str
    result: str
    fmpy: float | None = None
    csv: float | None = None


def clocks_scenario(path: Path, stop: float, directory: Path) -> str:
    """Clocks (Scheduled Execution only): its triggered input clock inClock2 driven by a table true
    at the points 0, 1, 8 and 9 s, as its modelDescription's tick table says (tests/test_clocks.py)."""
    directory.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{s},true\n{s + STEP / 2!r},false\n" for s in (0, 1, 8, 9))
    (directory / "ticks.csv").write_text(f"t,tick\n{rows}{stop!r},false\n")
    return scenario(path, stop).replace("[instances.m]", 'connections = ["trigger.tick -> m.inClock2"]\n'
                                        '[instances.trigger]\ntable = "ticks.csv"\ninterpolation = "hold"\n'
                                        "[instances.m]")


def measure(model: str, fmi: int, interface: str, directory: Path, root: Path = REFERENCE_DIR) -> Row:
    """One table row: run it, say how it ended, the largest differences."""
    path, stop = fmu_path(model, fmi, root), STOP_TIMES.get(model, 10.0)
    if model == "Clocks":  # Scheduled Execution: fmpy 0.3.32 cannot simulate it, there is no Clocks_out.csv
        if interface != INTERFACES[0]:
            return Row(model, fmi, interface, "no such interface (Scheduled Execution only)")
        run = frictwin_run(clocks_scenario(path, stop, directory), directory)
        return Row(model, fmi, "scheduled-execution", run.status or f"exit code {run.returncode}")
    if interface == "model-exchange" and not model_exchange_available():
        return Row(model, fmi, interface, "not yet")
    tolerance = ME_TOLERANCE if interface == "model-exchange" else None
    run = frictwin_run(scenario(path, stop, interface, tolerance), directory)
    if run.returncode != 0 or not run.messages:
        lines = run.stderr.strip().splitlines()
        why = lines[-1].split(f"{path}: ")[-1] if lines else f"exit code {run.returncode}"
        return Row(model, fmi, interface, f"refused: {why}")
    row = Row(model, fmi, interface, run.status)
    try:
        row.fmpy = max(against_fmpy(run, fmpy_run(path, stop, interface)).values(), default=0.0)
    except Exception as exc:  # what fmpy cannot run
        row.result += f" (fmpy: {exc})"
    common = against_csv(run, model, root) if (root / f"{model}_out.csv").exists() else {}
    row.csv = max(common.values()) if common else None  # None: no output of the CSV is one of ours
    return row


def table(rows: list[Row]) -> str:
    def number(x: float | None) -> str:
        return "—" if x is None else ("0" if x == 0 else f"{x:.1e}")

    lines = ["| model | FMI | interface | result | max rel. diff. vs fmpy | vs `<Model>_out.csv` |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r.model} | {r.fmi}.0 | {r.interface} | {r.result} | {number(r.fmpy)} | {number(r.csv)} |"
              for r in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=REFERENCE_DIR, help="the Reference FMUs (fmi2/, fmi3/, CSVs)")
    args = parser.parse_args()
    if not args.dir.exists():
        sys.exit(f"no Reference FMUs at {args.dir}")
    with tempfile.TemporaryDirectory(prefix="frictwin-reference-") as tmp:
        rows = [measure(m, fmi, i, Path(tmp) / f"{m}-{fmi}-{i}", args.dir)
                for m, fmi in models(args.dir) for i in INTERFACES]
    print(table(rows))


if __name__ == "__main__":
    main()
