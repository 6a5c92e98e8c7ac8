"""Our FMUs in importers that do less than our master, or differently: a plain importer that
sets no input before initialisation ends and reads outputs right after doStep, and a loose
importer that imposes tolerance 1e-4 (OMSimulator does). Each must get our master's run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from components import all_components
from orchestrator import read_log, run_scenario
from tests.support.harness import Fmu, fmu_file

H = 1e-3
STEPS = 1000


def signal(name: str, t: float) -> float:
    """The inputs both importers apply; y starts at 0.3 rad (a plant with x1_start = 0.3)."""
    if name == "y":
        return 0.3 + 0.1 * math.sin(5 * t)
    return {"u": 10.0, "x": 0.5, "x2_hat": 2.0, "theta1_hat": 5.0, "theta2_hat": 11.0}.get(name, 0.3) * math.sin(
        3 * t + len(name)
    )


PARAMETERS = {"Sensor": {"noise_variance": 1e-4, "seed": 3}, "Pendulum": {"tau_max": 8.0}}


def master_jacobi(tmp_path, model: str, fmi: int) -> dict[str, np.ndarray]:
    """Our master, Jacobi coupling, the model's inputs from a table held at each sample."""
    inputs = [v.name for v in all_components()[model].inputs]
    times = [k * 1_000_000 / 1e9 for k in range(STEPS + 1)]
    lines = [",".join(["time", *inputs])] + [",".join([repr(t)] + [repr(signal(n, t)) for n in inputs]) for t in times]
    (tmp_path / "in.csv").write_text("\n".join(lines) + "\n")
    params = ", ".join(f"{k} = {float(v)!r}" for k, v in PARAMETERS.get(model, {}).items())
    scenario = [
        'name = "plain"',
        f"stop_time = {STEPS * H!r}",
        f"step = {H!r}",
        'coupling = "jacobi"',
        f"connections = [{', '.join(f'{chr(34)}in.{n} -> m.{n}{chr(34)}' for n in inputs)}]",
        "[instances.m]",
        f'model = "{model}"',
        f"fmi_version = {fmi}",
        f"parameters = {{ {params} }}",
    ]
    if inputs:
        scenario += ["[instances.in]", 'table = "in.csv"', 'interpolation = "hold"']
    (tmp_path / "plain.toml").write_text("\n".join(scenario) + "\n")
    assert run_scenario(tmp_path / "plain.toml", tmp_path / "plain.mcap").completed
    topic = read_log(tmp_path / "plain.mcap").topic("m")
    return {name: topic[name] for name in topic.fields}


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("model", list(all_components()))
def test_plain_importer_gets_our_masters_run(tmp_path, model, fmi):
    """Parameters set, initialisation left without any input, then per step: set the inputs,
    doStep, read every output (as fmpy's simulate_ssp, libcosim or a hand-written loop do)."""
    component = all_components()[model]
    inputs = [v.name for v in component.inputs]
    outputs = [v.name for v in component.outputs]
    fmu = Fmu(model, fmi, **PARAMETERS.get(model, {})).start()
    rows = []
    for k in range(STEPS):
        t = k * 1_000_000 / 1e9  # the master's integer-ns time base, for the same last bits
        for name in inputs:
            fmu.set(name, signal(name, t))
        fmu.do_step(t, H)
        rows.append(fmu.get_many(outputs))
    ours = np.array(rows)
    master = master_jacobi(tmp_path, model, fmi)
    for j, name in enumerate(outputs):
        assert np.array_equal(ours[:, j], master[name][1:]), name
    if model == "IIObserverPendulum":  # x2_hat(0) = 0 from y(0) = 0.3, not 0.43 from y = 0 at initialisation
        assert abs(ours[0, outputs.index("x2_hat")]) < 0.01


@pytest.mark.parametrize("fmi", [2, 3])
def test_feedthrough_outputs_right_after_do_step_hold_the_previous_input(fmi):
    """As documented in each FMU: an output that depends on an input is computed from the
    inputs as they are; after doStep they are still the last step's, until the importer sets new ones."""
    f = Fmu("IIObserverPendulum", fmi).start()
    f.set("y", 0.3)
    f.do_step(0.0, H)
    before = f.get("x2_hat")
    f.set("y", 0.31)
    after = f.get("x2_hat")
    assert after - before == pytest.approx(0.01 / 0.7013, rel=1e-9)  # kappa = k1 / J times the new sample


# T2 (docs/model-notes.md): our ordered coupling written out for fmpy's FMU2Slave
T2 = {
    "reference": ("Reference", dict(form=0, A=0.3, b=2.0, omega=7.0)),
    "plant": ("Pendulum", dict(vartheta=330.0)),
    "sensor": ("Sensor", {}),
    "observer": ("IIObserverPendulum", dict(k1=1.0, gamma1=0.03, gamma2=1.0, vartheta=330.0)),
    "controller": ("AdaptiveTrackingController", dict(kp=1600.0, kv=1100.0, vartheta=330.0)),
}
ORDERED = [
    ("plant", "x1", "sensor", "x"),
    ("sensor", "y", "observer", "y"),
    ("sensor", "y", "controller", "y"),
    ("observer", "x2_hat", "controller", "x2_hat"),
    ("observer", "theta1_hat", "controller", "theta1_hat"),
    ("observer", "theta2_hat", "controller", "theta2_hat"),
    ("reference", "xd", "controller", "xd"),
    ("reference", "xd_dot", "controller", "xd_dot"),
    ("reference", "xd_ddot", "controller", "xd_ddot"),
    ("controller", "u", "plant", "u"),
    ("plant", "u_applied", "observer", "u"),
]
SIGNALS = [
    ("plant", "x2"),
    ("observer", "x2_hat"),
    ("observer", "theta1_hat"),
    ("observer", "theta2_hat"),
    ("controller", "u"),
]


def loose_importer(T: float, tolerance: float, extra: dict) -> np.ndarray:
    """T2 in fmpy with setupExperiment(toleranceDefined = true, tolerance) on every FMU."""
    fmus = {}
    for name, (model, params) in T2.items():
        path = fmu_file(model, 2)
        md = read_model_description(path)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=model, instanceName=name)
        vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        slave.instantiate()
        slave.setupExperiment(tolerance=tolerance, startTime=0.0)
        slave.enterInitializationMode()
        for key, value in {**params, **extra.get(name, {})}.items():
            ref, kind = vr[key]
            (slave.setReal([ref], [value]) if kind == "Real" else slave.setInteger([ref], [int(value)]))
        fmus[name] = (slave, {k: r for k, (r, _) in vr.items()})

    def exchange() -> None:
        for a, x, b, y in ORDERED:
            (sa, va), (sb, vb) = fmus[a], fmus[b]
            sb.setReal([vb[y]], sa.getReal([va[x]]))

    exchange()
    for slave, _ in fmus.values():
        slave.exitInitializationMode()
    n = int(round(T / H))
    out = np.zeros((n + 1, len(SIGNALS)))
    for k in range(n + 1):
        if k > 0:
            exchange()
        out[k] = [fmus[i][0].getReal([fmus[i][1][v]])[0] for i, v in SIGNALS]
        for slave, _ in fmus.values():
            slave.doStep(k * H, H) if k < n else slave.terminate()
    return out


def test_loose_importer_tolerance_is_bounded_by_max_tolerance(tmp_path):
    """Tolerance 1e-4 from the importer: the default bound (1e-10) gives our master's run within
    1e-8 of every signal's range; without a bound (max_tolerance = 1) the importer's 1e-4 would
    move the controller's torque by far more."""
    T = 5.0
    assert run_scenario("t2-tracking-ii", tmp_path / "t2.mcap", stop_time=T).completed
    log = read_log(tmp_path / "t2.mcap")
    master = np.column_stack([log.topic(i)[v] for i, v in SIGNALS])
    span = np.ptp(master, axis=0)
    bounded = np.max(np.abs(loose_importer(T, 1e-4, {}) - master), axis=0) / span
    assert np.all(bounded < 1e-8), dict(zip(SIGNALS, bounded, strict=True))
    unbound = {"plant": {"max_tolerance": 1.0}, "observer": {"max_tolerance": 1.0}}
    loose = np.max(np.abs(loose_importer(T, 1e-4, unbound) - master), axis=0) / span
    assert loose[-1] > 1e-4, dict(zip(SIGNALS, loose, strict=True))
