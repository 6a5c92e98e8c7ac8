"""The stepping kernel (``cosim.kernel``) against the Python loop: the same rows, bit for bit, on
every shipped scenario, under both couplings and noise seeds, and the same ending (status,
message, rows kept) when an FMU fails mid-batch, asks to stop, or a value becomes non-finite.

The failing FMUs are our Sensor with one line of its sources changed (as tests/support/run_fmus.py
does): from t = ``TRIGGER`` its doStep returns fmi2Error / fmi3Error, or asks to stop
(fmi2Discard with fmi2Terminated, or terminateSimulation).
"""

from __future__ import annotations

import logging
import shutil
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from components.core.fmu_build import compile_binary
from orchestrator.cosim.run import kernel
from orchestrator.cosim.run import loop as execution
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.algorithm import AFTER_TRANSFER
from orchestrator.cosim.run.master import run
from orchestrator.paths import FMU_DIR, SCENARIO_DIR
from tests.support.rows import Rows

pytestmark = pytest.mark.skipif(kernel.library() is None, reason="the stepping kernel is not built (frictwin build)")

TRIGGER = 1.5005  # simulated seconds: in the second batch, not at its start
SCENARIOS = sorted(SCENARIO_DIR.glob("*.toml"))
_FMI2_STEP = "    return (fmi2Status)fw_do_step(INST, currentCommunicationPoint, communicationStepSize);\n"
_FMI2_TERMINATED = (
    "    if (s != fmi2Terminated) return (fmi2Status)fw_not_supported(INST, "
    '"fmi2GetBooleanStatus");\n    *value = fmi2False;\n'
)
_FMI3_FLAG = (
    "    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;\n"
    "    if (terminateSimulation) *terminateSimulation = fmi3False;\n"
)
_FMI3_RETURN = "    return (fmi3Status)status;\n}\n\nfmi3Status fmi3ActivateModelPartition"
PATCHES = {  # (kind, fmi) -> [(file, old, new)]
    ("error", 2): [
        ("fw_fmi2.c", _FMI2_STEP, f"    if (currentCommunicationPoint >= {TRIGGER}) return fmi2Error;\n{_FMI2_STEP}")
    ],
    ("error", 3): [
        (
            "fw_fmi3.c",
            _FMI3_RETURN,
            f"    if (currentCommunicationPoint >= {TRIGGER}) return fmi3Error;\n{_FMI3_RETURN}",
        )
    ],
    ("stop", 2): [
        (
            "fw_fmi2.c",
            _FMI2_STEP,
            f"    if (currentCommunicationPoint >= {TRIGGER}) {{ stopped = 1; return fmi2Discard; }}\n{_FMI2_STEP}",
        ),
        ("fw_fmi2.c", _FMI2_TERMINATED, _FMI2_TERMINATED.replace("fmi2False", "stopped")),
        ("fw_fmi2.c", "fmi2Status fmi2DoStep(", "static int stopped;\n\nfmi2Status fmi2DoStep("),
    ],
    ("stop", 3): [
        (
            "fw_fmi3.c",
            _FMI3_FLAG,
            f"{_FMI3_FLAG}    if (terminateSimulation && "
            f"currentCommunicationPoint >= {TRIGGER}) *terminateSimulation = 1;\n",
        )
    ],
}


def _build(kind: str, fmi: int, folder: Path) -> Path:
    staged = folder / f"{kind}-fmi{fmi}"
    with zipfile.ZipFile(FMU_DIR / f"fmi{fmi}" / "Sensor.fmu") as zf:
        zf.extractall(staged)
    shutil.rmtree(staged / "binaries")
    for name, old, new in PATCHES[(kind, fmi)]:
        source = staged / "sources" / name
        text = source.read_text()
        assert text.count(old) == 1, f"the runtime's {name} changed: adapt tests/cosim/test_kernel.py"
        source.write_text(text.replace(old, new))
    compile_binary(staged, folder / f"{kind}-fmi{fmi}-build")
    fmu = folder / f"{kind}-fmi{fmi}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        for path in sorted(staged.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(staged).as_posix())
    return fmu


@pytest.fixture(scope="module")
def failing(tmp_path_factory) -> dict[tuple[str, int], Path]:
    folder = tmp_path_factory.mktemp("kernel-fmus")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(PATCHES, pool.map(lambda key: _build(*key, folder), PATCHES), strict=True))


def both(s: sc.Scenario, caplog, **options) -> dict[str, tuple]:
    """The scenario on each path: path -> (result, rows, the path that ran)."""
    out = {}
    for path, enabled in (("kernel", True), ("python", False)):
        kernel.ENABLED[0] = enabled
        caplog.clear()
        try:
            with caplog.at_level(logging.DEBUG, logger="orchestrator.cosim.run.loop"):
                rows = Rows()
                result = run(s, [rows], **options)
        finally:
            kernel.ENABLED[0] = True
        ran = next(r.getMessage().split()[1] for r in caplog.records if r.getMessage().startswith("stepping:"))
        out[path] = (result, rows, ran)
    return out


def assert_same(out: dict[str, tuple]) -> None:
    (a, ra, _), (b, rb, ran) = out["kernel"], out["python"]
    assert ran == "python"
    assert (a.status, a.message, a.samples, a.end_ns) == (b.status, b.message, b.samples, b.end_ns)
    assert ra.t_ns.tobytes() == rb.t_ns.tobytes()
    assert [len(t) for t in ra.times] == [len(t) for t in rb.times]  # the same batches
    assert ra.all.shape == rb.all.shape and ra.all.tobytes() == rb.all.tobytes()  # NaN-safe, bit for bit


def shortened(path: Path, stop: float = 2.5) -> sc.Scenario:
    s = sc.load(path)
    s.stop_ns = min(s.stop_ns, s.start_ns + round(stop * 1e9))
    return s


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_gives_the_same_bits_on_both_paths(path, caplog):
    s = shortened(path)
    out = both(s, caplog)
    assert_same(out)
    result, rows, ran = out["kernel"]
    assert result.completed and result.samples == s.n_steps + 1 == len(rows.t_ns)
    assert ran == "kernel"  # FMI 2.0/3.0 co-simulation FMUs and input tables


@pytest.mark.parametrize("sample", ["after_step", AFTER_TRANSFER])
def test_jacobi_gives_the_same_bits_and_differs_from_ordered(sample, caplog):
    s = shortened(SCENARIO_DIR / "t2-tracking-ii.toml", 1.2)
    ordered = both(s, caplog)
    s.coupling = "jacobi"
    jacobi = both(s, caplog, sample=sample)
    assert_same(jacobi)
    assert jacobi["kernel"][2] == "kernel"
    assert not np.array_equal(jacobi["kernel"][1].all, ordered["kernel"][1].all)


def test_noise_seeds_give_the_python_paths_draws(caplog):
    def noisy(seed: int) -> sc.Scenario:
        s = shortened(SCENARIO_DIR / "hydro-1-ii.toml", 1.5)
        s.connections[1].noise_variance = 1e-4
        s.connections[1].quantum = 1e-5
        s.connections[1].factor, s.connections[1].offset = 1.5, 0.25
        s.seed = seed
        return s

    five, six = both(noisy(5), caplog), both(noisy(6), caplog)
    assert_same(five)
    assert_same(six)
    assert five["kernel"][2] == "kernel"
    assert not np.array_equal(five["kernel"][1].all, six["kernel"][1].all)


def with_sensor(fmu: Path, stop: float = 3.0, coupling: str = "ordered") -> sc.Scenario:
    s = shortened(SCENARIO_DIR / "t1-sine-ii.toml", stop)
    s.instances["sensor"].fmu, s.instances["sensor"].model = fmu, None
    s.coupling = coupling
    return s


@pytest.fixture(params=["overlapped", "serial"])
def overlap(request):
    """The kernel on its worker thread beside the observers (the default in the main thread), or
    called batch by batch (other threads)."""
    execution.OVERLAP[0] = request.param == "overlapped"
    yield request.param
    execution.OVERLAP[0] = True


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("coupling", ["ordered", "jacobi"])
def test_an_error_mid_batch_ends_both_paths_alike(fmi, coupling, failing, caplog, overlap):
    out = both(with_sensor(failing[("error", fmi)], coupling=coupling), caplog)
    assert_same(out)
    result, rows, ran = out["kernel"]
    assert ran == "kernel" and result.status == "error"
    assert f"instance 'sensor' (Sensor): doStep failed at t={TRIGGER + 0.0005:.9g}" in result.message
    assert result.samples == len(rows.t_ns) == 1502  # the points before the failing step's end


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_terminate_request_ends_both_paths_alike(fmi, failing, caplog, overlap):
    out = both(with_sensor(failing[("stop", fmi)]), caplog)
    assert_same(out)
    result, rows, ran = out["kernel"]
    assert ran == "kernel" and result.status == "terminated"
    at = TRIGGER + 0.0005 if fmi == 2 else TRIGGER + 0.0015  # lastSuccessfulTime / the step's end
    assert f"instance 'sensor' (Sensor) asked to stop at t={at:.9g} s" in result.message
    assert rows.t_ns[-1] == result.end_ns


def test_a_non_finite_value_stops_both_paths_at_its_point(caplog, overlap):
    """A connection factor of 1e308 on plant.x1 -> sensor.x makes the observer's estimates overflow
    within two steps: the run ends with the points before it, diverged, on both paths (the
    Python loop finds it when it flushes, the kernel at the point)."""
    s = shortened(SCENARIO_DIR / "t1-sine-ii.toml", 3.0)
    c = next(c for c in s.connections if c.target == ("sensor", "x"))
    c.factor = 1e308
    out = both(s, caplog)
    assert_same(out)
    result, rows, ran = out["kernel"]
    assert ran == "kernel" and result.status == "diverged"
    assert "instance 'observer' variable 'theta1_hat' is not finite (-inf) at t=0.002 s" == result.message
    assert len(rows.t_ns) == result.samples == 2 and np.isfinite(rows.all).all()


def test_overlapped_and_serial_kernel_runs_give_the_same_bits(caplog, overlap):
    assert_same(both(shortened(SCENARIO_DIR / "t2-rich-sm.toml", 3.5), caplog))


def test_diverging_model_ends_both_paths_alike(caplog):
    s = shortened(SCENARIO_DIR / "t2-tracking-ii.toml", 5.0)
    sc.apply_overrides(s, sets=["controller.kv=-200"])
    out = both(s, caplog)
    assert_same(out)
    assert out["kernel"][0].status == "diverged" and out["kernel"][2] == "kernel"


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("first", [True, False], ids=["stopper-first", "stopper-last"])
def test_input_tables_stay_in_step_when_an_fmu_asks_to_stop(fmi, first, failing, caplog, tmp_path):
    """Input tables count their steps in Python; the kernel sets the count where it returns, so
    the final sample after a terminate request reads the tables' row of that point on both
    paths, whether the FMU that stops steps before or after them."""
    text = (SCENARIO_DIR / "twin-replay-sines-ii.toml").read_text()
    text = text.replace("../calibrations/", f"{SCENARIO_DIR.parent / 'calibrations'}/")
    last = '    "source.u -> observer.u",\n'
    text = text.replace(last, last + '    "truth.x1 -> stopper.x",\n')
    stopper = f'[instances.stopper]\nfmu = "{failing[("stop", fmi)]}"\n\n'
    text = text.replace("[instances.source]", stopper + "[instances.source]") if first else text + "\n" + stopper
    (tmp_path / "s.toml").write_text(text)
    s = shortened(tmp_path / "s.toml", 3.0)
    assert (list(s.instances)[0] == "stopper") == first
    out = both(s, caplog)
    assert_same(out)
    result, rows, ran = out["kernel"]
    assert ran == "kernel" and result.status == "terminated" and rows.t_ns[-1] == result.end_ns


def test_calls_that_end_mid_batch_give_the_same_bits(caplog, overlap, monkeypatch):
    """With no wall-time budget every kernel call returns after 8 points, mid-batch: the rows and
    the batches are those of the Python loop all the same."""
    monkeypatch.setattr(kernel, "BUDGET_NS", 0)
    assert_same(both(shortened(SCENARIO_DIR / "t2-tracking-ii-encoder.toml", 2.2), caplog))
