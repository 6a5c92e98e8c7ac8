"""FMI 1.0 co-simulation and model exchange (issue 23) on FMI 1.0 FMUs other tools exported.

The FMUs are the third-party corpus's (``../shared/third-party-fmus``; the tests skip, saying so,
when a file is absent): MWORKS.Sysplorer 2025b's BouncingBall, CoupledClutches and DFFREG (FMI 1.0
CS and ME, cross-check layout with ``_ref.csv``) and the ViProMa ``identity`` FMU from libcosim's
tests (one input and one output of each FMI 1.0 type, the outputs aliases of the inputs).

Expectations, all independent of frictwin:

* co-simulation: fmpy's ``FMU1Slave`` driven here at the same communication points
  t_n = n * step_ns / 1e9 with the same step (start values, inputs, fmiInitializeSlave without a
  stop time, then inputs and fmiDoStep per step): every output within 1e-12 of its range (they
  are equal, bit for bit); the cross-check ``_ref.csv`` at its times on our grid (the right
  limit at an event) within 1e-12 too (MWORKS' CS solver does not depend on the step);
* model exchange: fmpy's ``simulate_fmu`` (CVODE at the same tolerance) at output interval 2^-7 s,
  where its points start + n*h are exactly ours (asserted): within 1e-4 of each output's range;
  free fall before the first bounce analytically; DFFREG equal to the CS ``_ref.csv`` (its ME
  ``_ref.csv`` never changes: the tool that wrote it missed the time events);
* the identity FMU's outputs equal the typed input table feeding it, point by point.
"""

from __future__ import annotations

import csv
import ctypes
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_fmus import frictwin_run, relative
from orchestrator.paths import ROOT

CORPUS = ROOT.parent / "shared" / "third-party-fmus"
MWORKS = CORPUS / "TongYuan-MC+fmus" / "MWORKS.Sysplorer2025b" / "1.0"
IDENTITY = CORPUS / "open-simulation-platform+libcosim" / "tests" / "data" / "fmi1" / "identity.fmu"
G = 9.80665  # the BouncingBall's gravity (its z at 0.02 s is -0.196133)


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is absent (the third-party FMU corpus, ../shared/third-party-fmus)")
    return path


def mworks(kind: str, model: str, suffix: str = ".fmu") -> Path:
    return need(MWORKS / kind / "linux64" / model / f"{model}{suffix}")


# -- independent references --------------------------------------------------------------------


def fmpy_cs(path: Path, stop: float, step_ns: int, start: dict | None = None, inputs: dict | None = None) -> dict:
    """fmpy's FMU1Slave at t_n = n * step_ns / 1e9: every output's values, t_0 included."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMU1Slave

    md = read_model_description(str(path))
    fmu = FMU1Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="reference",
    )
    for name in ("fmi1InitializeSlave", "fmi1DoStep"):  # fmpy declares them as returning a string
        fmu._functions[name].restype = ctypes.c_int
    fmu.instantiate()
    calls = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}
    by_name = {v.name: v for v in md.modelVariables}

    def put(name, value):
        v = by_name[name]
        getattr(fmu, f"set{calls[v.type]}")([v.valueReference], [value])

    def get(v):
        value = getattr(fmu, f"get{calls[v.type]}")([v.valueReference])[0]
        return value.decode() if isinstance(value, bytes) else value

    for name, value in (start or {}).items():
        put(name, value)
    inputs = inputs or {}
    for name, f in inputs.items():
        put(name, f(0.0))
    fmu.initialize(0.0, None)  # as frictwin: no stop time
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    rows = {v.name: [get(v)] for v in outputs}
    for n in range(round(stop * 1e9 / step_ns)):
        t = n * step_ns / 1e9
        for name, f in inputs.items():
            put(name, f(t))
        fmu.doStep(t, step_ns / 1e9)
        for v in outputs:
            rows[v.name].append(get(v))
    fmu.terminate()
    fmu.freeInstance()
    return rows


def fmpy_me(path: Path, stop: float, step: float, tolerance: float, signal=None) -> np.ndarray:
    from fmpy import simulate_fmu

    return simulate_fmu(
        str(path),
        fmi_type="ModelExchange",
        stop_time=stop,
        output_interval=step,
        relative_tolerance=tolerance,
        record_events=False,
        input=signal,
    )


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def held(path: Path, column: str):
    """f(t): the table's value of ``column`` at t, held from the last row at or before t."""
    header, body = read_csv(path)
    times, values = np.array([float(r[0]) for r in body]), [float(r[header.index(column)]) for r in body]
    return lambda t: values[max(int(np.searchsorted(times, t, side="right")) - 1, 0)]


def two_rows_per_time(src: Path, dst: Path) -> Path:
    """The table with the first and the last row of each time (an event's left and right values):
    MWORKS' _in.csv repeats a time four times, more than a table takes."""
    header, body = read_csv(src)
    keep = [
        r for i, r in enumerate(body) if i in (0, len(body) - 1) or body[i - 1][0] != r[0] or body[i + 1][0] != r[0]
    ]
    with open(dst, "w", newline="") as f:
        csv.writer(f).writerows([header, *keep])
    return dst


def against_ref(run, topic: str, ref: Path) -> dict[str, float]:
    """max |ours - ref| / range(ref) per column, at the reference times on our grid (right limits)."""
    header, body = read_csv(ref)
    index = {int(t): i for i, t in enumerate(run.times_ns[topic])}
    rows = [
        (index.get(round(float(r[0]) * 1e9)), r)
        for k, r in enumerate(body)
        if k + 1 == len(body) or body[k + 1][0] != r[0]
    ]
    rows = [(i, r) for i, r in rows if i is not None]
    assert len(rows) > 20
    out = {}
    for j, name in enumerate(header[1:], 1):
        ours = np.array([run.messages[topic][i][name] for i, _ in rows], dtype=float)
        theirs = np.array([float(r[j]) for _, r in rows])
        out[name] = float(np.max(np.abs(ours - theirs)) / (np.ptp(theirs) or 1.0))
    return out


def scenario(
    stop: float,
    step: float,
    instances: dict[str, dict],
    connections: list[tuple[str, str]] = (),
    record: dict[str, list[str]] | None = None,
) -> str:
    """Scenario text: ``instances`` name -> {key: value} (values written as TOML by repr/quotes)."""

    def value(v):
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return "true" if v is True else "false" if v is False else repr(v)

    lines = [f"stop_time = {stop!r}", f"step = {step!r}"]
    for name, keys in instances.items():
        lines += [f"[instances.{name}]", *(f"{k} = {value(v)}" for k, v in keys.items())]
    if record:
        lines += ["[record]", *(f"{k} = [{', '.join(value(n) for n in v)}]" for k, v in record.items())]
    for a, b in connections:
        lines += ["[[connections]]", f'from = "{a}"', f'to = "{b}"']
    return "\n".join(lines) + "\n"


def ours(text: str, tmp_path: Path, *options: str):
    """``python -m orchestrator run`` of the scenario text; it must complete."""
    run = frictwin_run(text, tmp_path, *options)
    assert run.returncode == 0, run.stderr
    assert run.status == "completed", run.metadata
    return run


# -- co-simulation -----------------------------------------------------------------------------


def test_co_simulation_equals_fmpy_and_the_cross_check_results(tmp_path):
    """BouncingBall (10 s at 10 ms) and DFFREG (Integer outputs, 21 s at 1 ms), FMI 1.0 CS."""
    for model, stop, step in (("BouncingBall", 10.0, 0.01), ("DFFREG", 21.0, 0.001)):
        path = mworks("cs", model)
        run = ours(scenario(stop, step, {"m": {"fmu": str(path)}}), tmp_path / model)
        assert run.metadata["frictwin.run"]["m.fmi_version"] == "1.0"
        ref = fmpy_cs(path, stop, round(step * 1e9))
        assert set(run.schemas["/m"]["properties"]) - {"t"} == set(ref)
        for name, values in ref.items():
            assert relative(run.values(name), values) <= 1e-12, (model, name)
        assert max(against_ref(run, "/m", mworks("cs", model, "_ref.csv")).values()) <= 1e-12
    assert run.schemas["/m"]["properties"]["dateout1"]["type"] == "integer"
    for name, seconds in (("dateout1", [6, 13, 20]), ("dateout2", [6, 16])):  # its time events, on the grid
        assert list(run.times_ns["/m"][1:][np.diff(run.values(name)) != 0]) == [s * 10**9 for s in seconds]


def test_an_input_table_drives_an_fmi1_input(tmp_path):
    """CoupledClutches CS, its cross-check input (step2, held) through a table instance, 1.5 s at 1 ms."""
    path = mworks("cs", "CoupledClutches")
    table = two_rows_per_time(mworks("cs", "CoupledClutches", "_in.csv"), tmp_path / "in.csv")
    outputs = ["J1_w", "J2_w", "J3_w", "J4_w"]
    run = ours(
        scenario(
            1.5,
            0.001,
            {"u": {"table": str(table), "interpolation": "hold"}, "cc": {"fmu": str(path)}},
            [("u.step2", "cc.step2")],
            {"cc": outputs},
        ),
        tmp_path,
    )
    ref = fmpy_cs(path, 1.5, 10**6, inputs={"step2": held(table, "step2")})
    for name in outputs:
        assert relative(run.values(name, "/cc"), ref[name]) <= 1e-12, name
    assert max(against_ref(run, "/cc", mworks("cs", "CoupledClutches", "_ref.csv")).values()) <= 1e-12
    # the clutch engages: J4 moves only once step2 is 1 (from 0.9 s)
    t, w4 = run.times_ns["/cc"] / 1e9, np.array(run.values("J4_w", "/cc"))
    assert np.all(w4[t < 0.9] == 0.0) and np.max(np.abs(w4)) > 0.1


def test_a_parameter_is_set_with_set(tmp_path):
    """FMI 1.0 parameters (variability="parameter", causality internal) take --set like FMI 2.0's."""
    path = mworks("cs", "BouncingBall")
    text = scenario(4.0, 0.01, {"m": {"fmu": str(path)}})
    default = ours(text, tmp_path / "default")
    run = ours(text, tmp_path / "set", "--set", "m.coef=0.5")
    assert '"coef": 0.5' in run.metadata["frictwin.run"]["m.parameters"]
    ref = fmpy_cs(path, 4.0, 10**7, start={"coef": 0.5})
    for name in ("y", "z"):
        assert relative(run.values(name), ref[name]) <= 1e-12
    assert relative(run.values("y"), default.values("y")) > 1e-3  # the bounce loses more
    t, y = run.times_ns["/m"] / 1e9, np.array(run.values("y"))
    free = t < 2.0  # before the first bounce, at sqrt(40/g) = 2.02 s: free fall from 20 m
    assert np.max(np.abs(y[free] - (20 - G * t[free] ** 2 / 2))) <= 1e-4 * 20


def test_every_fmi1_type_through_a_table_and_connections(tmp_path):
    """Real, Integer, Boolean and String: a typed table -> identity a -> identity b, ordered coupling;
    the identity's outputs are aliases of its inputs, so both equal the table at every point."""
    need(IDENTITY)
    table = tmp_path / "typed.csv"
    table.write_text(
        "time,r,i,b,s\n0,0.5,-3,false,a\n0.05,1.25,7,true,bc\n0.1,-2.5,2147483647,false,\n"
        "0.2,3.0,-2147483648,true,x y\n"
    )
    types = {"i": "Int32", "b": "Boolean", "s": "String"}
    pairs = [("r", "real"), ("i", "integer"), ("b", "boolean"), ("s", "string")]
    connections = [(f"u.{c}", f"a.{v}In") for c, v in pairs] + [(f"a.{v}Out", f"b.{v}In") for _, v in pairs]
    run = ours(
        scenario(
            0.2,
            0.01,
            {
                "u": {"table": str(table), "interpolation": "hold", "types": types},
                "a": {"fmu": str(IDENTITY)},
                "b": {"fmu": str(IDENTITY)},
            },
            connections,
        ),
        tmp_path / "run",
    )
    header, body = read_csv(table)
    times = [float(r[0]) for r in body]
    for topic in ("/a", "/b"):
        props = run.schemas[topic]["properties"]
        assert [props[f"{v}Out"]["type"] for _, v in pairs] == ["number", "integer", "boolean", "string"]
        for k, t_ns in enumerate(run.times_ns[topic]):
            row = body[max(i for i, t in enumerate(times) if t * 1e9 <= t_ns + 0.5)]
            expected = [float(row[1]), int(row[2]), row[3] == "true", row[4]]
            assert [run.messages[topic][k][f"{v}Out"] for _, v in pairs] == expected, (topic, t_ns)


# -- model exchange ------------------------------------------------------------------------------

H = 2.0**-7  # fmpy's points start + n*h are exactly ours, t_n = n * step_ns / 1e9


@pytest.mark.parametrize(("model", "stop", "tolerance"), [("BouncingBall", 10.0, 1e-6), ("DFFREG", 21.0, 1e-6)])
def test_model_exchange_equals_fmpy(model, stop, tolerance, tmp_path):
    path = mworks("me", model)
    run = ours(scenario(stop, H, {"m": {"fmu": str(path), "tolerance": tolerance}}), tmp_path)
    assert run.metadata["frictwin.run"]["m.interface"] == "model-exchange"
    ref = fmpy_me(path, stop, H, tolerance)
    assert np.array_equal(ref["time"], run.times_ns["/m"] / 1e9)  # the same points
    for name in ref.dtype.names[1:]:
        assert relative(run.values(name), ref[name]) <= 1e-4, name
    if model == "BouncingBall":
        t, y, z = run.times_ns["/m"] / 1e9, np.array(run.values("y")), np.array(run.values("z"))
        free = t < 2.0
        assert np.max(np.abs(y[free] - (20 - G * t[free] ** 2 / 2))) <= 1e-5 * 20
        assert np.max(np.abs(z[free] + G * t[free])) <= 1e-9 * 20
        assert np.sum(np.diff(np.sign(z)) > 0) == 4  # it bounces (state events) at 2.02, 5.05, 7.32, 9.03 s
    else:  # its ME _ref.csv never changes (the tool missed the time events): the CS one
        assert max(against_ref(run, "/m", mworks("cs", model, "_ref.csv")).values()) == 0.0


def test_model_exchange_with_an_input_event_equals_fmpy(tmp_path):
    """CoupledClutches ME, step2 stepping from 0 to 1 at 0.875 s (a grid point) through a table."""
    path = mworks("me", "CoupledClutches")
    table = tmp_path / "step.csv"
    table.write_text("time,step2\n0,0\n0.875,0\n0.875,1\n1.5,1\n")
    signal = np.array([(0.0, 0.0), (0.875, 0.0), (0.875, 1.0), (1.5, 1.0)], dtype=[("time", float), ("step2", float)])
    outputs = ["J1_w", "J2_w", "J3_w", "J4_w"]
    run = ours(
        scenario(
            1.5,
            H,
            {"u": {"table": str(table), "interpolation": "hold"}, "cc": {"fmu": str(path), "tolerance": 1e-8}},
            [("u.step2", "cc.step2")],
            {"cc": outputs},
        ),
        tmp_path / "run",
    )
    ref = fmpy_me(path, 1.5, H, 1e-8, signal)
    assert np.array_equal(ref["time"], run.times_ns["/cc"] / 1e9)
    for name in outputs:
        assert relative(run.values(name, "/cc"), ref[name]) <= 1e-5, name


# -- sessions, the kernel, compare, failures ------------------------------------------------------


def _bits(make, sets=(), session=None) -> tuple:
    from orchestrator import run_scenario
    from tests.cosim.test_reuse import Capture

    cap = Capture()
    run_scenario(make(), None, [cap], sets=list(sets), session=session)
    return cap.run()


def test_session_reuse_equals_fresh_runs_bit_for_bit():
    """Two runs in one Session (CS: fmiResetSlave and the start values again; ME: a new instance)
    equal fresh runs; a reset identity has its inputs' start values back."""
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.run.reuse import Session

    cs, me = mworks("cs", "BouncingBall"), mworks("me", "BouncingBall")
    need(IDENTITY)

    def make():
        return sc.from_dict(
            {
                "name": "fmi1",
                "stop_time": 3.0,
                "step": 0.01,
                "instances": {
                    "cs": {"fmu": str(cs)},
                    "me": {"fmu": str(me), "tolerance": 1e-6},
                    "id": {"fmu": str(IDENTITY)},
                },
            }
        )

    p, q = ["cs.coef=0.5", "me.coef=0.6", "id.realIn=2.5", 'id.stringIn="abc"', "id.integerIn=4"], []
    fresh_p, fresh_q = _bits(make, p), _bits(make, q)
    assert fresh_p[0] == "completed" and fresh_p[4] != fresh_q[4]
    with Session() as session:
        assert _bits(make, p, session) == fresh_p
        assert _bits(make, q, session) == fresh_q  # P's values gone
        assert _bits(make, p, session) == fresh_p
        assert (session.loaded, session.reused) == (3 + 2, 2 * 2)  # the ME instance is made anew each run


def test_the_kernel_and_the_python_loop_agree_and_compare_says_so(tmp_path, monkeypatch):
    path = mworks("cs", "CoupledClutches")
    text = scenario(1.5, 0.001, {"cc": {"fmu": str(path), "parameters": {"step2": 1.0}}})
    kernel = ours(text, tmp_path / "kernel")
    monkeypatch.setenv("FRICTWIN_KERNEL", "0")
    python = ours(text, tmp_path / "python")
    assert kernel.messages["/cc"] == python.messages["/cc"]
    compare = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchestrator",
            "compare",
            str(tmp_path / "kernel" / "run.mcap"),
            str(tmp_path / "python" / "run.mcap"),
            "--rtol",
            "0",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert compare.returncode == 0, compare.stdout + compare.stderr


def test_the_stepping_kernel_takes_fmi1_co_simulation():
    from orchestrator.cosim.run import kernel
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.run.algorithm import Algorithm
    from orchestrator.cosim.run.system import System

    if kernel.library() is None:
        pytest.skip("the stepping kernel is not built")
    s = sc.from_dict(
        {
            "name": "k",
            "stop_time": 0.1,
            "step": 0.01,
            "instances": {"cc": {"fmu": str(mworks("cs", "CoupledClutches"))}},
        }
    )
    system = System(s)
    try:
        assert kernel.why_not(Algorithm(system, s)) == ""
    finally:
        system.close()


def rewritten(src: Path, dst: Path, drop: str = "", md=None) -> Path:
    """A copy of the FMU without the entries whose names hold ``drop``, its modelDescription through ``md``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if drop and drop in item.filename:
                continue
            data = zin.read(item)
            zout.writestr(item, md(data) if md is not None and item.filename == "modelDescription.xml" else data)
    return dst


def tool_coupling(md: bytes) -> bytes:
    start, end = md.index(b"<CoSimulation_StandAlone>"), md.index(b"</CoSimulation_StandAlone>")
    return (
        md[:start] + b'<CoSimulation_Tool><Capabilities/><Model entryPoint="fmu://identity.exe" '
        b'manualStart="false" type="application/x-some-tool"/></CoSimulation_Tool>'
        + md[end + len(b"</CoSimulation_StandAlone>") :]
    )


@pytest.mark.parametrize(
    ("case", "said"), [("no-linux-binary", "identity.so"), ("tool-coupling", "tool-coupling FMU (CoSimulation_Tool")]
)
def test_an_fmi1_fmu_frictwin_cannot_run_is_one_line(case, said, tmp_path):
    """Without the library of its modelIdentifier for this platform, or needing its tool: exit 2, one line."""
    fmu = tmp_path / f"{case}.fmu"
    if case == "no-linux-binary":
        rewritten(need(IDENTITY), fmu, drop="linux64")
    else:
        rewritten(need(IDENTITY), fmu, md=tool_coupling)
    path = tmp_path / "s.toml"
    path.write_text(scenario(0.1, 0.01, {"m": {"fmu": str(fmu)}}))
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(tmp_path / "o.mcap")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "instances.m" in lines[0] and said in lines[0], proc.stderr


def test_direct_dependency_feeds_ordered_coupling(tmp_path):
    """An output's DirectDependency (none listed: no feedthrough) lets it feed its own input; without
    the element the output depends on every input and the same loop is refused as algebraic."""
    from orchestrator.cosim.run import scenario as sc
    from orchestrator.cosim.run.system import System
    from orchestrator.errors import UserError

    def direct_dependency(md: bytes) -> bytes:
        for element, names in (
            (b"Real                  ", b""),
            (b"Boolean               ", b"<Name>integerIn</Name><Name> realIn </Name>"),
        ):
            old = b'causality="output" alias="alias"><' + element + b"/></ScalarVariable>"
            assert md.count(old) == 1
            md = md.replace(
                old, old.replace(b"/></Scalar", b"/><DirectDependency>" + names + b"</DirectDependency></Scalar")
            )
        return md

    fmu = rewritten(need(IDENTITY), tmp_path / "identity-dd.fmu", md=direct_dependency)

    def system(path: Path) -> System:
        return System(
            sc.from_dict(
                {
                    "name": "dd",
                    "stop_time": 0.1,
                    "step": 0.01,
                    "instances": {"m": {"fmu": str(path)}},
                    "connections": ["m.realOut -> m.realIn"],
                }
            )
        )

    with pytest.raises(UserError, match="algebraic loop"):
        system(need(IDENTITY))
    s = system(fmu)
    try:
        assert s.slaves["m"].variables["realOut"].dependencies == []
        assert s.slaves["m"].variables["booleanOut"].dependencies == ["integerIn", "realIn"]
        assert s.slaves["m"].variables["integerOut"].dependencies is None  # no element: every input
    finally:
        s.close()


def test_close_calls_only_what_the_fmi1_state_machine_allows():
    """fmiTerminateSlave only after fmiInitializeSlave; fmiFreeSlaveInstance always once instantiated."""
    from fmpy import read_model_description

    from orchestrator.cosim.slaves.fmi1 import Fmi1Slave

    path = mworks("cs", "BouncingBall")
    md = read_model_description(str(path))
    for initialise in (False, True):
        slave = Fmi1Slave("m", path, md)
        slave.instantiate()
        calls, fmu = [], slave.fmu
        for name in ("terminate", "freeInstance"):
            real = getattr(fmu, name)
            setattr(fmu, name, lambda real=real, name=name, calls=calls: (calls.append(name), real())[1])
        slave.start(0.0, {"coef": 0.7})
        if initialise:
            slave.exit_initialization()
            assert slave.get_values(["y", "coef"]) == [20.0, 0.7]
        slave.close()
        assert calls == (["terminate", "freeInstance"] if initialise else ["freeInstance"])


def test_model_exchange_with_the_cross_check_input_equals_the_co_simulation_fmu(tmp_path):
    """CoupledClutches ME (CVODE, 1e-6) and CS (MWORKS' own solver) on the cross-check _in.csv: within
    5e-4 of range of each other (the CS solver's tolerance is 1e-4), and of the ME _ref.csv (forward
    Euler at 3 ms) within 1e-2."""
    table = two_rows_per_time(mworks("me", "CoupledClutches", "_in.csv"), tmp_path / "in.csv")
    outputs = ["J1_w", "J2_w", "J3_w", "J4_w"]
    run = ours(
        scenario(
            1.5,
            0.001,
            {
                "u": {"table": str(table), "interpolation": "hold"},
                "cs": {"fmu": str(mworks("cs", "CoupledClutches"))},
                "me": {"fmu": str(mworks("me", "CoupledClutches")), "tolerance": 1e-6},
            },
            [("u.step2", "cs.step2"), ("u.step2", "me.step2")],
            {"cs": outputs, "me": outputs},
        ),
        tmp_path,
    )
    for name in outputs:
        assert relative(run.values(name, "/me"), run.values(name, "/cs")) <= 5e-4, name
    assert max(against_ref(run, "/me", mworks("me", "CoupledClutches", "_ref.csv")).values()) <= 1e-2


OTHERS = [  # FMI 1.0 CS FMUs of the corpus by other tools: (file under the corpus, stop time, step)
    ("open-simulation-platform+demo-cases/dp-ship/NLPobserver.fmu", 20.0, 0.04),  # 20-sim 4.7.0
    ("open-simulation-platform+demo-cases/dp-ship/OSOM.fmu", 20.0, 0.04),
    ("open-simulation-platform+demo-cases/dp-ship/ReferenceGenerator.fmu", 20.0, 0.04),
    ("open-simulation-platform+demo-cases/dp-ship/ThMPC.fmu", 20.0, 0.04),
    ("open-simulation-platform+demo-cases/gunnerus-palfinger-crane/fmus/ThrusterDrive.fmu", 5.0, 0.001),
    ("open-simulation-platform+demo-cases/tutorial-fmus/Mass.fmu", 5.0, 0.01),  # OSP cpp-fmu
]


@pytest.mark.slow
@pytest.mark.parametrize(("file", "stop", "step"), OTHERS, ids=[Path(f).stem for f, _, _ in OTHERS])
def test_other_tools_fmi1_co_simulation_equals_fmpy(file, stop, step, tmp_path):
    path = need(CORPUS / file)
    run = ours(scenario(stop, step, {"m": {"fmu": str(path)}}), tmp_path)
    ref = fmpy_cs(path, stop, round(step * 1e9))
    assert ref and set(run.schemas["/m"]["properties"]) - {"t"} == set(ref)
    for name, values in ref.items():
        assert relative(run.values(name), values) <= 1e-12, name


def test_a_discarded_step_is_a_failure_that_says_the_last_successful_time():
    """FMI 1.0 cannot ask to stop: stop_requested is None; it asks fmiGetRealStatus(fmiLastSuccessfulTime)."""
    from fmpy import read_model_description

    from orchestrator.cosim.slaves.fmi1 import Fmi1Slave

    slave = Fmi1Slave("m", need(IDENTITY), read_model_description(str(IDENTITY)))
    try:
        slave.instantiate()
        slave.start(0.0, {})
        slave.exit_initialization()
        t, h = ctypes.c_double(0.25), ctypes.c_double(0.01)
        f, args = slave.stepper(t, h)
        assert f(*args) == 0
        assert slave.stop_requested() is None
        assert slave.messages[-1] == "the step was discarded (fmiLastSuccessfulTime 0.26 s)"
    finally:
        slave.close()
