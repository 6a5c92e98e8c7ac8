"""Two sets of FMUs through ``frictwin run``, against fmpy: the FMI Reference FMUs and the third-party corpus.

**Reference FMUs.** Every model in ``../shared/reference-fmus`` (FMI 2.0 and 3.0) runs through the
command line at 1 ms communication steps, once per interface: co-simulation, and model exchange once
``orchestrator.cosim.slaves.model_exchange.slave`` exists (the rows say "not yet" before). Each recorded output is
compared with ``fmpy.simulate_fmu`` at the same step (and the same tolerance for model exchange) and
with the repository's ``<Model>_out.csv`` at its sample times (the right limit at an event):
max |a - b| / max |b| per signal, the largest over the model's outputs.

**Third-party corpus.** Every FMU of ``tests/support/corpus/manifest.toml`` (files in
``../shared/third-party-fmus``: FMI 1.0, 2.0 and 3.0 from many exporting tools) runs through the
command line per interface, with its ``_in.csv`` as an input table where it has one, and again through
fmpy at the same communication points: co-simulation driven here with fmpy's ``FMU1Slave`` /
``FMU2Slave`` / ``FMU3Slave`` at exactly frictwin's points ``t_k = (start_ns + k * step_ns) / 1e9``
(fmpy's ``simulate_fmu`` computes ``start + k * h`` in floating point, and steps to input events,
which FMUs with internal fixed steps or variable-step solvers amplify); model exchange with
``simulate_fmu`` and CVODE at the manifest's tolerance (its points differ from ours in the last bit
at most, which moves a sampled ODE solution far less than the 1e-4 compared). Verdicts: agrees
(1e-6 of each signal's max |value| for co-simulation, 1e-4 for model exchange), refused (a non-zero
exit before the run: the line), differs, failed (the run stopped with an error), crashed (killed by
a signal, or a Python traceback), no reference (fmpy could not run it). Logs are read with the mcap
library and ``json`` alone. Prints Markdown tables with counts:

    .venv/bin/python -m benchmarks.reference_fmus [--dir ../shared/reference-fmus]
        [--corpus ../shared/third-party-fmus] [--set reference|corpus|both] [--only ID ...]

``tests/cosim/test_importer_reference.py`` and ``tests/cosim/test_third_party_corpus.py`` use the helpers here.
"""

from __future__ import annotations

import argparse
import base64
import csv
import importlib.util
import json
import math
import os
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
STOP_TIMES = {
    "BouncingBall": 3.0,
    "Dahlquist": 10.0,
    "Feedthrough": 2.0,
    "Resource": 1.0,
    "Roberts": 10.0,
    "Stair": 10.0,
    "StateSpace": 10.0,
    "VanDerPol": 20.0,
    "Clocks": 10.0,
}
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


def scenario(
    path: Path,
    stop: float,
    interface: str | None = None,
    tolerance: float | None = None,
    parameters: dict | None = None,
    record: list[str] | None = None,
    name: str = "m",
) -> str:
    """A one-instance scenario for the FMU at ``path``."""
    lines = [f"stop_time = {stop!r}", f"step = {STEP!r}", f"[instances.{name}]", f"fmu = {json.dumps(str(path))}"]
    if interface:
        lines.append(f"interface = {json.dumps(interface)}")
    if tolerance is not None:
        lines.append(f"tolerance = {tolerance!r}")
    if parameters:
        lines.append(
            "parameters = { " + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in parameters.items()) + " }"
        )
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
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(log), *options],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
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
    return simulate_fmu(
        str(path),
        fmi_type=kind,
        start_time=0.0,
        stop_time=stop,
        output_interval=STEP,
        start_values=start_values or {},
        **extra,
    )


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
    return {
        name: relative(run.values(name, topic), result[name][index].tolist())
        for name in result.dtype.names
        if name != "time" and name in run.messages[topic][0]
    }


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
    return importlib.util.find_spec("orchestrator.cosim.slaves.model_exchange.slave") is not None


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
    at the points 0, 1, 8 and 9 s, as its modelDescription's tick table says (tests/cosim/test_clocks.py)."""
    directory.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{s},true\n{s + STEP / 2!r},false\n" for s in (0, 1, 8, 9))
    (directory / "ticks.csv").write_text(f"t,tick\n{rows}{stop!r},false\n")
    return scenario(path, stop).replace(
        "[instances.m]",
        'connections = ["trigger.tick -> m.inClock2"]\n'
        '[instances.trigger]\ntable = "ticks.csv"\ninterpolation = "hold"\n'
        "[instances.m]",
    )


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

    lines = [
        "| model | FMI | interface | result | max rel. diff. vs fmpy | vs `<Model>_out.csv` |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r.model} | {r.fmi}.0 | {r.interface} | {r.result} | {number(r.fmpy)} | {number(r.csv)} |" for r in rows
    ]
    return "\n".join(lines)


# -- the third-party corpus ----------------------------------------------------------------------

CORPUS_DIR = ROOT.parent / "shared" / "third-party-fmus"
MANIFEST = ROOT / "tests" / "support" / "corpus" / "manifest.toml"
#: interface in the manifest -> frictwin's scenario name
CORPUS_INTERFACES = {"cs": "co-simulation", "me": "model-exchange"}
#: agreement required: max |a - b| <= RTOL * max |b| + ATOL per signal
CORPUS_RTOL = {"cs": 1e-6, "me": 1e-4}
CORPUS_ATOL = 1e-12
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Expectation:
    """What an interface of a corpus FMU must do: "agree", or "refused" with ``reason`` (a fragment
    of frictwin's one-line refusal) and ``standard`` (why the FMI standard allows refusing it)."""

    expect: str = "agree"
    reason: str = ""
    standard: str = ""


@dataclass(frozen=True)
class CorpusFmu:
    """One ``[[fmu]]`` table of the manifest (see its header for the fields)."""

    id: str
    file: str
    sha256: str
    repo: str
    path: str
    commit: str
    licence: str
    tool: str
    fmi: str
    interfaces: tuple[str, ...]
    platform: str
    needs_compile: bool
    start_time: float
    stop_time: float
    step: float
    inputs: str | None = None
    record: tuple[str, ...] | None = None
    tolerance: float | None = None
    validate: bool = True
    note: str = ""
    expectations: dict[str, Expectation] = field(default_factory=dict)

    def location(self, root: Path = CORPUS_DIR) -> Path:
        """Where the FMU's file is (``file`` is relative to the corpus folder)."""
        return root / self.file

    def expectation(self, interface: str) -> Expectation:
        """What the manifest expects of this interface ("cs" or "me")."""
        return self.expectations[interface]

    @property
    def points(self) -> tuple[int, int, int]:
        """(start_ns, step_ns, steps): frictwin's time base for this FMU's runs."""
        start, step = round(self.start_time * NS_PER_S), round(self.step * NS_PER_S)
        return start, step, (round(self.stop_time * NS_PER_S) - start) // step


def load_manifest(path: Path = MANIFEST) -> tuple[list[CorpusFmu], list[dict]]:
    """The corpus FMUs and the system structures (``[[ssp]]`` tables, as read) of the manifest."""
    import tomllib

    with open(path, "rb") as f:
        data = tomllib.load(f)
    fmus = []
    for table_ in data.get("fmu", []):
        t = dict(table_)
        default = Expectation(t.pop("expect", "agree"), t.pop("reason", ""), t.pop("standard", ""))
        expectations = {}
        for interface in t["interfaces"]:
            over = t.pop(interface, {})
            expectations[interface] = Expectation(
                over.get("expect", default.expect),
                over.get("reason", default.reason),
                over.get("standard", default.standard),
            )
        t["interfaces"], t["expectations"] = tuple(t["interfaces"]), expectations
        if "record" in t:
            t["record"] = tuple(t["record"])
        fmus.append(CorpusFmu(**t))
    return fmus, list(data.get("ssp", []))


def sha256_of(path: Path) -> str:
    """The file's sha256, hex: the manifest pins every corpus file by it."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_table(path: Path) -> tuple[list[int], dict[str, list[float]]]:
    """A cross-check style ``_in.csv``: (times in integer ns, read exactly from the decimals; columns).
    A time may repeat (events; the cross-check files repeat some up to four times)."""
    from decimal import Decimal

    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r]
    header, body = rows[0], rows[1:]
    times = [int((Decimal(r[0].strip()) * NS_PER_S).to_integral_value()) for r in body]
    return times, {name.strip(): [float(r[j]) for r in body] for j, name in enumerate(header) if j}


def sample_table(times: list[int], column: list[float], t_ns: int) -> float:
    """The table's value at ``t_ns``: the last row at or before it (the right value at an event),
    linear towards the next row with weights from the integer nanoseconds."""
    import bisect

    i = bisect.bisect_right(times, t_ns) - 1
    if i < 0:
        raise ValueError(f"the table starts after t={t_ns / NS_PER_S} s")
    if i == len(times) - 1:
        return column[i]
    t0, t1 = times[i], times[i + 1]
    return (t1 - t_ns) / (t1 - t0) * column[i] + (t_ns - t0) / (t1 - t0) * column[i + 1]


def _model_description(path: Path):
    from fmpy import read_model_description

    return read_model_description(str(path), validate=False)


def connected_inputs(fmu: CorpusFmu, md, root: Path = CORPUS_DIR) -> list[str]:
    """The FMU's inputs that the input table has a column for."""
    if not fmu.inputs:
        return []
    _, columns = read_table(root / fmu.inputs)
    return [v.name for v in md.modelVariables if v.causality == "input" and v.name in columns]


def compared_names(fmu: CorpusFmu, md) -> list[str]:
    """What is compared: the manifest's ``record``, else every output fmpy can read (not Binary or Clock)."""
    if fmu.record:
        return list(fmu.record)
    return [v.name for v in md.modelVariables if v.causality == "output" and v.type not in ("Binary", "Clock")]


def corpus_scenario(fmu: CorpusFmu, interface: str, root: Path = CORPUS_DIR) -> str:
    """A scenario of the FMU as instance ``m`` (and the input table as instance ``inputs``)."""
    md = _model_description(fmu.location(root))
    inputs = connected_inputs(fmu, md, root)
    lines = [
        f"name = {json.dumps(fmu.id)}",
        f"start_time = {fmu.start_time!r}",
        f"stop_time = {fmu.stop_time!r}",
        f"step = {fmu.step!r}",
    ]
    if inputs:
        lines.append("connections = [" + ", ".join(json.dumps(f"inputs.{n} -> m.{n}") for n in inputs) + "]")
    lines += [
        "[instances.m]",
        f"fmu = {json.dumps(str(fmu.location(root)))}",
        f"interface = {json.dumps(CORPUS_INTERFACES[interface])}",
    ]
    if interface == "me" and fmu.tolerance is not None:
        lines.append(f"tolerance = {fmu.tolerance!r}")
    if not fmu.validate:
        lines.append("validate = false")
    if inputs:
        lines += ["[instances.inputs]", f"table = {json.dumps(str(root / fmu.inputs))}"]
    if fmu.record:
        lines += ["[record]", f"m = [{', '.join(json.dumps(r) for r in fmu.record)}]"]
    return "\n".join(lines) + "\n"


# -- the reference: fmpy at frictwin's communication points ------------------------------------------


def _accessors(fmu_obj, md, names: list[str]):
    """(name, get(), size) per compared variable; FMI 3.0 arrays by their dimensions' start values."""
    variables = {v.name: v for v in md.modelVariables}
    by_vr = {v.valueReference: v for v in md.modelVariables}
    out = []
    for name in names:
        v = variables[name]
        kind = (
            {
                "Real": "Real",
                "Integer": "Integer",
                "Enumeration": "Integer",
                "Boolean": "Boolean",
                "String": "String",
            }.get(v.type)
            if md.fmiVersion in ("1.0", "2.0")
            else ("Int64" if v.type == "Enumeration" else v.type)
        )
        size = 1
        for d in getattr(v, "dimensions", None) or []:
            size *= int(d.start) if d.start is not None else int(by_vr[d.valueReference].start)
        get = getattr(fmu_obj, f"get{kind}")
        if md.fmiVersion.startswith("3"):
            out.append((name, (lambda g=get, vr=v.valueReference, n=size: g([vr], nValues=n)), size))
        else:
            out.append((name, (lambda g=get, vr=v.valueReference: g([vr])), size))
    return out


def _plain(values, size: int):
    """A read value as the log holds it: a scalar, or a list for an array; fmpy's strings are bytes."""
    values = [v.decode("utf-8") if isinstance(v, bytes) else v for v in values]
    return values if size > 1 else values[0]


def _setter(fmu_obj, md, names: list[str]):
    """set(values) for the connected (Real / Float64) inputs."""
    vrs = [next(v.valueReference for v in md.modelVariables if v.name == n) for n in names]
    f = fmu_obj.setFloat64 if md.fmiVersion.startswith("3") else fmu_obj.setReal
    return (lambda values: f(vrs, values)) if vrs else (lambda values: None)


def _slave(md, unzipdir: str):
    from fmpy.fmi1 import FMU1Slave
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    cls = {"1.0": FMU1Slave, "2.0": FMU2Slave}.get(md.fmiVersion, FMU3Slave)
    return cls(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="m")


def _step(slave, version: str, t: float, h: float) -> bool:
    """doStep; False when the FMU asks to stop (fmi2Discard with fmi2Terminated, terminateSimulation)."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2Terminated

    if version.startswith("3"):
        _, terminate, _, _ = slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        return not terminate
    try:
        slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    except FMICallException:
        if version == "2.0" and slave.getBooleanStatus(fmi2Terminated):
            return False
        raise
    return True


def reference_cs(fmu: CorpusFmu, root: Path = CORPUS_DIR) -> dict[str, list]:
    """The compared variables at every communication point of frictwin's run, fmpy's FMU*Slave
    stepped at exactly those points, in frictwin's order of calls: instantiate; FMI 2.0/3.0: start
    time, initialisation mode, inputs at t0 set and the variables read there, initialisation left;
    FMI 1.0: inputs at t0, initialize. Then per point k: inputs at t_k, read (the sample),
    doStep(t_k, h). Stops after the step in which the FMU asks to stop."""
    import shutil

    from fmpy import extract

    path = fmu.location(root)
    md = _model_description(path)
    start_ns, step_ns, steps = fmu.points
    times, columns = read_table(root / fmu.inputs) if fmu.inputs else ([], {})
    inputs = connected_inputs(fmu, md, root)
    unzipdir = extract(str(path))
    try:
        slave = _slave(md, unzipdir)
        slave.instantiate()
        read, put = _accessors(slave, md, compared_names(fmu, md)), _setter(slave, md, inputs)
        rows: dict[str, list] = {name: [] for name, _, _ in read}

        def exchange(t_ns: int, keep: bool = True) -> None:
            put([sample_table(times, columns[n], t_ns) for n in inputs])
            for name, get, size in read:
                values = get()
                if keep:
                    rows[name].append(_plain(values, size))

        t0 = start_ns / NS_PER_S
        if md.fmiVersion == "1.0":
            put([sample_table(times, columns[n], start_ns) for n in inputs])
            slave.initialize(tStart=t0)
        else:
            if md.fmiVersion == "2.0":
                slave.setupExperiment(startTime=t0)
                slave.enterInitializationMode()
            else:
                slave.enterInitializationMode(startTime=t0)
            exchange(start_ns, keep=False)
            slave.exitInitializationMode()
        for k in range(steps + 1):
            t_ns = start_ns + k * step_ns
            exchange(t_ns)
            if k == steps or not _step(slave, md.fmiVersion, t_ns / NS_PER_S, step_ns / NS_PER_S):
                if k < steps:
                    exchange(t_ns + step_ns)
                break
        slave.terminate()
        slave.freeInstance()
        return rows
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)


def held_signal(fmu: CorpusFmu, root: Path, inputs: list[str], grid: list[int]) -> np.ndarray:
    """fmpy's input for model exchange as the master applies it: the table sampled at the points
    and held between them. fmpy interpolates a continuous input linearly between the rows it is
    given, so where a value changes at t_k the row before it is repeated at t_k (fmpy's form of a
    step, an input event there, as the master's CVODE restart at a changed input)."""
    times, columns = read_table(root / fmu.inputs)
    sampled = {n: [sample_table(times, columns[n], t) for t in grid] for n in inputs}
    rows: list[tuple] = []
    for k, t in enumerate(grid):
        now = tuple(sampled[n][k] for n in inputs)
        if rows and rows[-1][1:] != now:
            rows.append((t / NS_PER_S, *rows[-1][1:]))
        rows.append((t / NS_PER_S, *now))
    return np.array(rows, dtype=[("time", np.float64)] + [(n, np.float64) for n in inputs])


def reference_me(fmu: CorpusFmu, root: Path = CORPUS_DIR) -> dict[str, list]:
    """The compared variables at frictwin's points from ``fmpy.simulate_fmu`` (model exchange,
    CVODE at the manifest's tolerance, events not recorded), the input table given to it sampled at
    the same points and held (``held_signal``); a point fmpy does not report (within 1 ns) is a
    missing sample."""
    from fmpy import simulate_fmu

    path = fmu.location(root)
    md = _model_description(path)
    start_ns, step_ns, steps = fmu.points
    grid = [start_ns + k * step_ns for k in range(steps + 1)]
    signal = None
    inputs = connected_inputs(fmu, md, root)
    if inputs:
        signal = held_signal(fmu, root, inputs, grid)
    names = compared_names(fmu, md)
    result = simulate_fmu(
        str(path),
        validate=False,
        fmi_type="ModelExchange",
        start_time=start_ns / NS_PER_S,
        stop_time=grid[-1] / NS_PER_S,
        output_interval=step_ns / NS_PER_S,
        relative_tolerance=fmu.tolerance,
        output=names,
        input=signal,
        record_events=False,
    )
    at = {round(t * NS_PER_S): i for i, t in enumerate(result["time"])}
    index = [at[t] for t in grid if t in at]
    values = {name: np.asarray(result[name][index]) for name in names}
    return {name: (v.reshape(len(index), -1) if v.ndim > 1 else v).tolist() for name, v in values.items()}


def has_clocks(path: Path) -> bool:
    """Whether the FMU declares FMI 3.0 Clocks (their reference is driven by ``reference_clocked``)."""
    return any(v.type == "Clock" for v in _model_description(path).modelVariables)


def clock_ticks(fmu: CorpusFmu, root: Path = CORPUS_DIR) -> dict[int, list[int]]:
    """Communication point -> value references of the input clocks that tick there: periodic
    (``constant`` or ``fixed``) input clocks at start + shift + i * interval, the decimals of the
    modelDescription read exactly into integer ns. A tick between points, or any other clock,
    raises NotImplementedError (the reference does not drive it)."""
    import zipfile
    from decimal import Decimal
    from xml.etree import ElementTree

    with zipfile.ZipFile(fmu.location(root)) as zf:
        variables = ElementTree.fromstring(zf.read("modelDescription.xml")).find("ModelVariables")
    start_ns, step_ns, steps = fmu.points
    stop_ns, ticks = start_ns + steps * step_ns, {}
    for clock in variables.iter("Clock"):
        kind, interval = clock.get("intervalVariability"), clock.get("intervalDecimal")
        if clock.get("causality") != "input" or kind not in ("constant", "fixed") or interval is None:
            raise NotImplementedError(f"clock {clock.get('name')!r} ({clock.get('causality')}, {kind})")
        period = int(Decimal(interval) * NS_PER_S)
        t = start_ns + int(Decimal(clock.get("shiftDecimal", "0")) * NS_PER_S)
        while t <= stop_ns:
            if (t - start_ns) % step_ns:
                raise NotImplementedError(f"clock {clock.get('name')!r} ticks between communication points")
            ticks.setdefault((t - start_ns) // step_ns, []).append(int(clock.get("valueReference")))
            t += period
    return ticks


def _event_iteration(fmu_obj) -> float | None:
    """fmi3UpdateDiscreteStates until it needs no more; the next time event (None: none); raises
    when the FMU asks to terminate (the reference does not follow a clocked FMU's termination)."""
    while True:
        again, terminate, _, _, defined, next_time = fmu_obj.updateDiscreteStates()
        if terminate:
            raise RuntimeError("the FMU asked to terminate in event mode")
        if not again:
            return next_time if defined else None


class _NoInput:
    """fmpy's CVODE wrapper applies an Input in its root function; the reference sets inputs itself."""

    def apply(self, *args, **kwargs) -> None:
        pass


def reference_clocked(fmu: CorpusFmu, interface: str, root: Path = CORPUS_DIR) -> dict[str, list]:
    """The compared variables of an FMI 3.0 FMU with periodic input clocks at frictwin's points,
    fmpy's FMU3Slave (event mode used) or FMU3Model with fmpy's CVODE driven here: per point k the
    inputs at t_k, then, where a clock ticks at t_k (or the FMU asked for an event), event mode with
    the clocks set and the event iteration, then the read; then the step to t_{k+1} (model exchange:
    CVODE stopped at t_{k+1} and at the FMU's time events)."""
    import shutil

    from fmpy import extract
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    path = fmu.location(root)
    md = _model_description(path)
    start_ns, step_ns, steps = fmu.points
    ticks = clock_ticks(fmu, root)
    times, columns = read_table(root / fmu.inputs) if fmu.inputs else ([], {})
    inputs = connected_inputs(fmu, md, root)
    unzipdir = extract(str(path))
    cs = interface == "cs"
    try:
        kind = md.coSimulation if cs else md.modelExchange
        obj = (FMU3Slave if cs else FMU3Model)(
            guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=kind.modelIdentifier, instanceName="m"
        )
        obj.instantiate(eventModeUsed=True) if cs else obj.instantiate()
        read, put = _accessors(obj, md, compared_names(fmu, md)), _setter(obj, md, inputs)
        rows: dict[str, list] = {name: [] for name, _, _ in read}
        tolerance = None if cs else fmu.tolerance
        obj.enterInitializationMode(tolerance=tolerance, startTime=start_ns / NS_PER_S)
        put([sample_table(times, columns[n], start_ns) for n in inputs])
        obj.exitInitializationMode()  # now in event mode
        stepper = _clocked_cs(obj, step_ns) if cs else _clocked_me(obj, md, fmu, start_ns)
        in_event, next_event = True, None
        for k in range(steps + 1):
            t_ns = start_ns + k * step_ns
            put([sample_table(times, columns[n], t_ns) for n in inputs])
            if in_event or k in ticks:
                if not in_event:
                    obj.enterEventMode()
                if k in ticks:
                    obj.setClock(ticks[k], [True] * len(ticks[k]))
                next_event = _event_iteration(obj)
                obj.enterStepMode() if cs else obj.enterContinuousTimeMode()
                stepper.restart(t_ns)
            for name, get, size in read:
                values = get()
                rows[name].append(_plain(values, size))
            if k < steps:
                in_event = stepper.step(t_ns, next_event)
        obj.terminate()
        obj.freeInstance()
        return rows
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)


class _clocked_cs:
    """doStep from t_k by h; True when the FMU asks for event handling at t_{k+1}."""

    def __init__(self, slave, step_ns: int):
        self.slave, self.h = slave, step_ns / NS_PER_S

    def restart(self, t_ns: int) -> None:
        pass

    def step(self, t_ns: int, next_event: float | None) -> bool:
        event, terminate, early, _ = self.slave.doStep(
            currentCommunicationPoint=t_ns / NS_PER_S, communicationStepSize=self.h
        )
        if terminate or early:
            raise RuntimeError("the FMU asked to terminate or returned early")
        return bool(event)


class _clocked_me:
    """fmpy's CVODE (as its simulate_fmu sets it up) from t_k to t_{k+1}, stopping at time events;
    True when an event (time or state) needs event mode at t_{k+1}."""

    def __init__(self, model, md, fmu: CorpusFmu, start_ns: int):
        from fmpy.sundials import CVodeSolver

        self.model, self.step_ns = model, fmu.points[1]
        self.solver = CVodeSolver(
            nx=md.numberOfContinuousStates,
            nz=md.numberOfEventIndicators,
            get_x=model.getContinuousStates,
            set_x=model.setContinuousStates,
            get_dx=model.getContinuousStateDerivatives,
            get_z=model.getEventIndicators,
            get_nominals=model.getNominalsOfContinuousStates,
            set_time=model.setTime,
            input=_NoInput(),
            startTime=start_ns / NS_PER_S,
            maxStep=(fmu.stop_time - fmu.start_time) / 50.0,
            relativeTolerance=fmu.tolerance,
        )

    def restart(self, t_ns: int) -> None:
        self.solver.reset(t_ns / NS_PER_S)

    def step(self, t_ns: int, next_event: float | None) -> bool:
        t, end = t_ns / NS_PER_S, (t_ns + self.step_ns) / NS_PER_S
        while True:
            target = end if next_event is None or next_event >= end else next_event
            state_event, _, t = self.solver.step(t, target)
            self.model.setTime(t)
            if state_event or (next_event is not None and t >= next_event):
                if t >= end:
                    return True
                raise NotImplementedError(f"an event inside a communication step (t={t})")
            if t >= end:
                return False


def _quiet(function, *args):
    """``function(*args)`` with the process's stdout and stderr on /dev/null: FMUs and fmpy's CVODE
    print to the C streams."""
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    return function(*args)


def _isolated(function, *args):
    """``function(*args)`` in a forked child process, so an FMU that crashes fmpy cannot take the
    caller with it; its exception is raised here, a child killed by a signal raises RuntimeError."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork")) as pool:
        try:
            return pool.submit(_quiet, function, *args).result()
        except BrokenProcessPool:
            raise RuntimeError("fmpy's process died (the FMU crashed it)") from None


def reference(fmu: CorpusFmu, interface: str, root: Path = CORPUS_DIR) -> dict[str, list]:
    """fmpy's values of the compared variables at frictwin's points: ``reference_clocked`` for an
    FMU with Clocks, else ``reference_cs`` or ``reference_me``."""
    if has_clocks(fmu.location(root)):
        return reference_clocked(fmu, interface, root)
    return reference_cs(fmu, root) if interface == "cs" else reference_me(fmu, root)


# -- one run against its reference ---------------------------------------------------------------


@dataclass
class CorpusRow:
    """One FMU and interface: how frictwin's run ended and how it compares with fmpy.

    ``verdict``: agrees, differs, refused, failed, crashed or "no reference"; ``line``: frictwin's
    refusal, error or crash line (or what differs); ``diffs``: max |a - b| / max |b| per signal."""

    fmu: CorpusFmu
    interface: str
    verdict: str
    line: str = ""
    returncode: int | None = None
    diffs: dict[str, float] = field(default_factory=dict)

    @property
    def max_diff(self) -> float | None:
        return max(self.diffs.values()) if self.diffs else None


def _last_line(text: str) -> str:
    lines = [x for x in text.strip().splitlines() if x.strip()]
    return lines[-1] if lines else ""


def short_line(line: str, root: Path = CORPUS_DIR) -> str:
    """A refusal or crash line without the generated scenario's path and with the corpus root as
    ``<corpus>``, the FMU cache as ``<cache>``: what frictwin says, shorter."""
    import re

    line = re.sub(r"^frictwin: error: \S*scenario\.toml: ", "", line)
    for where in {str(root), os.path.realpath(root)}:
        line = line.replace(where + "/", "<corpus>/")
    return re.sub(r"\S*/frictwin/fmus/[0-9a-f]{64}(\.\d+)?/", "<cache>/", line)


def _how_it_ended(fmu: CorpusFmu, interface: str, run: Run) -> CorpusRow | None:
    """A row for a run that did not complete (None when it did)."""
    if run.returncode < 0 or "Traceback (most recent call last)" in run.stderr:
        fatal = [x for x in run.stderr.splitlines() if "fatal:" in x or x.startswith(("Traceback", "  File"))]
        line = _last_line(run.stderr) if run.returncode >= 0 else (fatal[0] if fatal else f"signal {-run.returncode}")
        return CorpusRow(fmu, interface, "crashed", line, run.returncode)
    if run.returncode != 0:
        if run.status:  # the run started: an FMU error or divergence during it
            message = run.metadata["frictwin.result"].get("message", "")
            return CorpusRow(fmu, interface, "failed", f"{run.status}: {message}", run.returncode)
        return CorpusRow(fmu, interface, "refused", _last_line(run.stderr), run.returncode)
    if run.status not in ("completed", "terminated"):
        return CorpusRow(fmu, interface, "failed", f"status {run.status!r}", run.returncode)
    return None


def compare_corpus(run: Run, reference: dict[str, list], interface: str) -> tuple[dict[str, float], str]:
    """Per compared signal max |a - b| / max |b|, and what fails (empty when all agree)."""
    problems, diffs = [], {}
    for name, theirs in reference.items():
        if "/m" not in run.messages or name not in run.messages["/m"][0]:
            problems.append(f"{name} not recorded")
            continue
        ours = run.values(name)
        if len(ours) != len(theirs):
            problems.append(f"{name}: {len(ours)} samples, fmpy {len(theirs)}")
            continue
        diffs[name] = relative(ours, theirs)
        a, b = np.asarray(ours, dtype=object), np.asarray(theirs, dtype=object)
        if diffs[name] > CORPUS_RTOL[interface] and not _within(a, b, CORPUS_RTOL[interface]):
            problems.append(f"{name}: {diffs[name]:.2e} of its max |value|")
    return diffs, "; ".join(problems)


def _within(a, b, rtol: float) -> bool:
    """max |a - b| <= rtol * max |b| + CORPUS_ATOL (numbers), or equal (anything else)."""
    try:
        a, b = np.asarray(a.tolist(), dtype=np.float64), np.asarray(b.tolist(), dtype=np.float64)
    except (TypeError, ValueError):
        return a.tolist() == b.tolist()
    return (
        a.shape == b.shape
        and float(np.max(np.abs(a - b), initial=0.0)) <= rtol * float(np.max(np.abs(b), initial=0.0)) + CORPUS_ATOL
    )


def measure_corpus(fmu: CorpusFmu, interface: str, directory: Path, root: Path = CORPUS_DIR) -> CorpusRow:
    """Run one corpus FMU's interface through ``frictwin run`` and, when it completes, fmpy's reference."""
    run = frictwin_run(corpus_scenario(fmu, interface, root), directory)
    ended = _how_it_ended(fmu, interface, run)
    if ended is not None:
        return ended
    try:
        theirs = _isolated(reference, fmu, interface, root)
    except Exception as exc:  # what fmpy cannot run
        return CorpusRow(fmu, interface, "no reference", f"fmpy: {type(exc).__name__}: {exc}", run.returncode)
    diffs, problems = compare_corpus(run, theirs, interface)
    return CorpusRow(fmu, interface, "differs" if problems else "agrees", problems, run.returncode, diffs)


def meets_expectation(row: CorpusRow) -> bool:
    """The manifest's expectation: agreement, or a refusal whose line holds the reason; never a crash."""
    want = row.fmu.expectation(row.interface)
    if row.returncode is not None and row.returncode < 0:
        return False
    if want.expect == "refused":
        return row.verdict == "refused" and want.reason in row.line
    return row.verdict == "agrees"


def tool_family(tool: str) -> str:
    """The exporting tool without its version: "Dymola 2023x Refresh 1" -> "Dymola", "20-sim 4.7.1"
    -> "20-sim" (the words before the first later one holding a digit, before any parenthesis or comma)."""
    words = tool.split(" (")[0].split(",")[0].split()
    kept = words[:1]
    for word in words[1:]:
        if any(c.isdigit() for c in word):
            break
        kept.append(word)
    return " ".join(kept)


def corpus_table(rows: list[CorpusRow]) -> str:
    """The Markdown report over the corpus: one row per FMU and interface, then the counts."""
    from collections import Counter

    def number(x: float | None) -> str:
        return "—" if x is None else ("0" if x == 0 else f"{x:.1e}")

    lines = [
        "| FMU | tool | FMI | interface | verdict | max rel. diff. vs fmpy | as expected |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        verdict = r.verdict + (f": {short_line(r.line)}" if r.line and r.verdict != "agrees" else "")
        verdict = verdict.replace("|", "\\|")
        lines.append(
            f"| {r.fmu.id} | {r.fmu.tool} | {r.fmu.fmi} | {r.interface} | {verdict} | "
            f"{number(r.max_diff)} | {'yes' if meets_expectation(r) else 'NO'} |"
        )
    counts = Counter(r.verdict for r in rows)
    expected = sum(meets_expectation(r) for r in rows)
    lines += [
        "",
        f"{len(rows)} runs of {len({r.fmu.id for r in rows})} FMUs: "
        + ", ".join(f"{n} {v}" for v, n in counts.most_common())
        + f"; {expected} as the manifest expects.",
    ]
    for title, key in (
        ("exporting tool", lambda r: tool_family(r.fmu.tool)),
        ("FMI version", lambda r: r.fmu.fmi),
        ("interface", lambda r: r.interface),
    ):
        groups: dict[str, Counter] = {}
        for r in rows:
            groups.setdefault(key(r), Counter())[r.verdict] += 1
        lines.append(
            f"By {title}: "
            + "; ".join(f"{k} {', '.join(f'{n} {v}' for v, n in c.most_common())}" for k, c in sorted(groups.items()))
            + "."
        )
    return "\n".join(lines)


def corpus_rows(root: Path = CORPUS_DIR, only: list[str] | None = None) -> list[CorpusRow]:
    """Every FMU and interface of the manifest (or those whose id is in ``only``), measured."""
    fmus, _ = load_manifest()
    with tempfile.TemporaryDirectory(prefix="frictwin-corpus-") as tmp:
        return [
            measure_corpus(f, i, Path(tmp) / f"{f.id}-{i}", root)
            for f in fmus
            if not only or f.id in only
            for i in f.interfaces
        ]


def main() -> None:
    from collections import Counter

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=REFERENCE_DIR, help="the Reference FMUs (fmi2/, fmi3/, CSVs)")
    parser.add_argument("--corpus", type=Path, default=CORPUS_DIR, help="the third-party FMUs of the manifest")
    parser.add_argument("--set", choices=("reference", "corpus", "both"), default="both", help="which set to run")
    parser.add_argument("--only", nargs="*", help="corpus FMUs by id")
    args = parser.parse_args()
    if args.set in ("reference", "both"):
        if args.dir.exists():
            with tempfile.TemporaryDirectory(prefix="frictwin-reference-") as tmp:
                rows = [
                    measure(m, fmi, i, Path(tmp) / f"{m}-{fmi}-{i}", args.dir)
                    for m, fmi in models(args.dir)
                    for i in INTERFACES
                ]
            counts = Counter(r.result.split(" (")[0].split(":")[0] for r in rows)
            summary = ", ".join(f"{n} {v}" for v, n in counts.most_common())
            print(f"## Reference FMUs\n\n{table(rows)}\n\n{len(rows)} rows: {summary}.\n")
        else:
            print(f"no Reference FMUs at {args.dir}\n")
    if args.set in ("corpus", "both"):
        if args.corpus.exists():
            print("## Third-party corpus\n\n" + corpus_table(corpus_rows(args.corpus, args.only)))
        else:
            print(f"no third-party corpus at {args.corpus}")


if __name__ == "__main__":
    main()
