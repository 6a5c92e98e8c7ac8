"""Parallel stepping (scenario ``threads``): the kernel steps the FMUs of a point on N threads and
the run gives the same rows, batches, ending and message as on one thread; a failing step among
them ends the run as it does on one thread; a bad ``threads`` value is one line naming it.

The systems: copies of T2's closed loop (benchmarks/scale.py), Reference FMUs of FMI 2.0 and 3.0
side by side, third-party FMUs of the corpus when present, and the strict FMU (tests/support)
failing mid-run in an instance on the calling thread or on a pool thread.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import busy_fmu
from benchmarks.scale import generated
from orchestrator.cosim.run import kernel
from orchestrator.cosim.run import loop as execution
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run
from orchestrator.errors import UserError
from orchestrator.paths import ROOT
from tests.support import strict_fmu
from tests.support.rows import Rows

pytestmark = pytest.mark.skipif(kernel.library() is None, reason="the stepping kernel is not built (frictwin build)")

REF = ROOT.parent / "shared" / "reference-fmus"
CORPUS = ROOT.parent / "shared" / "third-party-fmus"


@pytest.fixture
def pools(monkeypatch) -> list[int]:
    """The threads each run's plan stepped on (``Plan.threads``), run after run."""
    seen: list[int] = []
    prepare = kernel.prepare

    def spy(execution_):
        plan = prepare(execution_)
        seen.append(plan.threads if plan is not None else 0)
        return plan

    monkeypatch.setattr(kernel, "prepare", spy)
    return seen


def ran(s: sc.Scenario, threads: int, caplog) -> tuple:
    s.threads = threads
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="orchestrator.cosim.run.loop"):
        rows = Rows()
        result = run(s, [rows])
    path = next(r.getMessage().split()[1] for r in caplog.records if r.getMessage().startswith("stepping:"))
    return result, rows, path


def assert_same(one: tuple, other: tuple) -> None:
    (a, ra, pa), (b, rb, pb) = one, other
    assert pa == pb == "kernel"
    assert (a.status, a.message, a.samples, a.end_ns) == (b.status, b.message, b.samples, b.end_ns)
    assert [t.tobytes() for t in ra.times] == [t.tobytes() for t in rb.times]  # the same batches
    assert ra.all.shape == rb.all.shape and ra.all.tobytes() == rb.all.tobytes()  # bit for bit


@pytest.fixture(params=["overlapped", "serial"])
def overlap(request):
    execution.OVERLAP[0] = request.param == "overlapped"
    yield request.param
    execution.OVERLAP[0] = True


def test_copies_of_t2_give_the_same_bits_on_one_two_and_three_threads(tmp_path, caplog, pools, overlap):
    path = generated(3, 1.5, tmp_path)  # 15 FMUs, two batches
    one = ran(sc.load(path), 1, caplog)
    assert one[0].completed and one[0].samples == 1501
    for threads in (2, 3, 40):
        assert_same(one, ran(sc.load(path), threads, caplog))
    assert pools == [1, 2, 3, 15]  # at most one thread per FMU


@pytest.mark.skipif(not REF.exists(), reason=f"the Reference FMUs are not at {REF}")
def test_reference_fmus_of_fmi_2_and_3_give_the_same_bits_on_two_threads(tmp_path, caplog, pools):
    instances = [("vdp2", 2, "VanDerPol"), ("vdp3", 3, "VanDerPol"), ("bb3", 3, "BouncingBall")]
    instances += [("dq3", 3, "Dahlquist"), ("bb2", 2, "BouncingBall"), ("dq2", 2, "Dahlquist")]
    text = "stop_time = 3.0\nstep = 0.001\n" + "".join(
        f'[instances.{name}]\nfmu = "{REF}/fmi{fmi}/{model}.fmu"\nfmi_version = {fmi}\n'
        for name, fmi, model in instances
    )
    (tmp_path / "ref.toml").write_text(text)
    one = ran(sc.load(tmp_path / "ref.toml"), 1, caplog)
    assert one[0].completed and one[0].samples == 3001
    assert_same(one, ran(sc.load(tmp_path / "ref.toml"), 2, caplog))
    assert_same(one, ran(sc.load(tmp_path / "ref.toml"), 4, caplog))
    assert pools == [1, 2, 4]


CORPUS_CS = [  # (file under the corpus, step): co-simulation FMUs of other tools that agree with fmpy
    ("TongYuan-MC+fmus/MWORKS.Sysplorer2025b/2.0/cs/linux64/CoupledClutches/CoupledClutches.fmu", 0.01),
    ("TongYuan-MC+fmus/MWORKS.Sysplorer2025b/3.0/cs/x86_64-linux/CoupledClutches/CoupledClutches.fmu", 0.01),
]


@pytest.mark.skipif(
    not all((CORPUS / f).exists() for f, _ in CORPUS_CS), reason=f"the third-party FMUs are not at {CORPUS}"
)
def test_third_party_fmus_give_the_same_bits_on_two_threads(tmp_path, caplog, pools):
    text = "stop_time = 1.0\nstep = 0.01\n"
    for i in range(4):
        text += f'[instances.cc{i}]\nfmu = "{CORPUS / CORPUS_CS[i % 2][0]}"\nfmi_version = {2 + i % 2}\n'
        text += f"parameters = {{ f = {0.2 + 0.1 * i!r} }}\n"
    (tmp_path / "cc.toml").write_text(text)
    one = ran(sc.load(tmp_path / "cc.toml"), 1, caplog)
    assert one[0].completed and one[0].samples == 101
    assert_same(one, ran(sc.load(tmp_path / "cc.toml"), 2, caplog))
    assert pools == [1, 2]


@pytest.fixture(scope="module")
def strict(tmp_path_factory) -> Path:
    return strict_fmu.build(tmp_path_factory.mktemp("strict-threads"))


def strict_system(fmu: Path, folder: Path, failing: dict[str, tuple[int, float]]) -> sc.Scenario:
    """Four strict instances a-d in a chain (a.x -> b.u ...), those of ``failing`` set to fail."""
    text = 'stop_time = 1.5\nstep = 0.001\nconnections = ["a.x -> b.u", "b.x -> c.u", "c.x -> d.u"]\n'
    for name in "abcd":
        fail, at = failing.get(name, (0, 0.0))
        text += f'[instances.{name}]\nfmu = "{fmu}"\nparameters = {{ k = 2.0, fail = {fail}, fail_at = {at} }}\n'
    (folder / "strict.toml").write_text(text)
    return sc.load(folder / "strict.toml")


@pytest.mark.parametrize(
    ("failing", "said"),
    [
        ({"b": (3, 0.5)}, "instance 'b' (Strict): doStep failed at t=0.5 s: fmi2DoStep failed as asked (t=0.5)"),
        ({"d": (3, 0.7)}, "instance 'd' (Strict): doStep failed at t=0.7 s: fmi2DoStep failed as asked (t=0.7)"),
        (  # the first failing step in order is reported, the one on the pool thread stepped too
            {"b": (5, 0.5), "d": (3, 0.5)},
            "instance 'b' (Strict): doStep failed at t=0.5 s: fmi2DoStep failed as asked (t=0.5)",
        ),
    ],
    ids=["caller", "pool-thread", "two-failing"],
)
def test_a_failing_step_ends_the_run_alike_on_one_and_two_threads(
    failing, said, strict, tmp_path, caplog, overlap, pools
):
    one = ran(strict_system(strict, tmp_path, failing), 1, caplog)
    two = ran(strict_system(strict, tmp_path, failing), 2, caplog)
    assert_same(one, two)
    result = two[0]
    assert result.status == "error" and said in result.message and pools == [1, 2]
    assert result.samples == round(min(at for _, at in failing.values()) / 0.001) + 1


def test_a_bad_threads_value_is_one_line_naming_the_file_and_field(tmp_path):
    for value in ("0", "-2", "1.5", '"two"', "true"):
        path = tmp_path / "bad.toml"
        path.write_text(f'threads = {value}\nstop_time = 0.01\n[instances.p]\nmodel = "Pendulum"\n')
        with pytest.raises(UserError, match=rf"^{path}: threads: expected an? (positive )?(integer|number)"):
            sc.load(path)
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", str(path), "-o", str(tmp_path / "x.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0 and "threads" in proc.stderr, proc.stderr


def test_busy_fmus_give_the_same_bits_on_two_threads(tmp_path, caplog, pools):
    """The benchmark's FMU (a doStep of ``work`` multiply-adds) in a ring of six."""
    fmu = busy_fmu.build(tmp_path)
    text = "stop_time = 0.5\nstep = 0.001\nconnections = [" + ", ".join(
        f'"b{i}.y -> b{(i + 1) % 6}.u"' for i in range(6)
    )
    text += "]\n" + "".join(
        f'[instances.b{i}]\nfmu = "{fmu}"\nparameters = {{ work = {50 * i}, a = {0.999 - 0.001 * i!r} }}\n'
        for i in range(6)
    )
    (tmp_path / "busy.toml").write_text(text)
    one = ran(sc.load(tmp_path / "busy.toml"), 1, caplog)
    assert_same(one, ran(sc.load(tmp_path / "busy.toml"), 2, caplog))
    assert one[0].completed and pools == [1, 2] and np.unique(one[1].all[-1]).size > 3


@pytest.fixture(scope="module")
def stoppers(tmp_path_factory) -> dict[int, Path]:
    """Our Sensor asking to stop from t = 1.5005 s (tests/cosim/test_kernel.py): FMI 2.0 by
    fmi2Discard and fmi2Terminated, FMI 3.0 by terminateSimulation."""
    from tests.cosim.test_kernel import _build

    folder = tmp_path_factory.mktemp("stoppers")
    return {fmi: _build("stop", fmi, folder) for fmi in (2, 3)}


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_stop_request_ends_the_run_alike_on_one_two_and_four_threads(fmi, stoppers, caplog, pools):
    from tests.cosim.test_kernel import with_sensor

    one = ran(with_sensor(stoppers[fmi]), 1, caplog)
    assert one[0].status == "terminated" and "instance 'sensor' (Sensor) asked to stop" in one[0].message
    assert_same(one, ran(with_sensor(stoppers[fmi]), 2, caplog))
    assert_same(one, ran(with_sensor(stoppers[fmi]), 4, caplog))
    assert pools == [1, 2, 4]


@pytest.fixture(scope="module")
def crash(tmp_path_factory) -> Path:
    """The crash FMU of tests/cosim/test_isolated.py (a mode chooses how its doStep fails)."""
    import zipfile

    import fmpy

    from tests.cosim.test_isolated import _CRASH_MD, CRASH_SOURCE

    folder = tmp_path_factory.mktemp("crash-threads")
    include = Path(fmpy.__file__).parent / "c-code"
    library = folder / "crash.so"
    subprocess.run(
        ["gcc", "-shared", "-fPIC", "-O1", "-I", str(include), "-o", str(library), str(CRASH_SOURCE)], check=True
    )
    with zipfile.ZipFile(folder / "crash.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", _CRASH_MD)
        zf.write(library, "binaries/linux64/crash.so")
    return folder / "crash.fmu"


@pytest.mark.parametrize(
    ("culprit", "mode", "said"),
    [
        ("d", 1, "fatal: SIGSEGV (segmentation fault) in instance 'd' (Crash): fmi2DoStep in the step from t=0.5 s"),
        ("a", 1, "fatal: SIGSEGV (segmentation fault) in instance 'a' (Crash): fmi2DoStep in the step from t=0.5 s"),
        ("a", 3, "instance 'a' (Crash): fmi2DoStep in the step from t=0.5 s did not return within the step timeout"),
        ("d", 3, "instance 'd' (Crash): fmi2DoStep in the step from t=0.5 s did not return within the step timeout"),
    ],
    ids=["segfault-pool", "segfault-caller", "hang-caller", "hang-pool"],
)
def test_a_crash_or_hang_on_either_thread_names_its_instance(culprit, mode, said, crash, tmp_path):
    """Four crash FMUs on two threads (a, b on the calling thread, c, d on the pool's): a crash
    or hang in one of them names it, as on one thread."""
    text = "stop_time = 1.0\nstep = 0.001\nthreads = 2\n[record]\n" + "".join(f'{n} = ["y"]\n' for n in "abcd")
    for n in "abcd":
        text += f'[instances.{n}]\nfmu = "{crash}"\nparameters = {{ mode = {mode if n == culprit else 0}, at = 0.5 }}\n'
    (tmp_path / "crash.toml").write_text(text)
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", "crash.toml", "-o", "crash.mcap", "--step-timeout", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert proc.returncode != 0 and said in proc.stderr, proc.stderr


@pytest.mark.parametrize("coupling", ["ordered", "jacobi"])
def test_instances_of_their_own_step_give_the_same_bits_on_two_and_four_threads(coupling, tmp_path, caplog, pools):
    """Copies of T2 whose observers and controllers step every 10th and 5th point: the threads
    step each instance at its own points only, as one thread does."""
    path = generated(2, 1.2, tmp_path)
    runs = []
    for threads in (1, 2, 4):
        s = sc.load(path)
        s.coupling = coupling
        for name, inst in s.instances.items():
            if name.endswith("observer") or name.endswith("controller"):
                inst.step_ns = 10_000_000 if name.endswith("observer") else 5_000_000
        runs.append(ran(s, threads, caplog))
    assert runs[0][0].samples == 1201 or runs[0][0].status == "diverged"
    assert_same(runs[0], runs[1])
    assert_same(runs[0], runs[2])
    assert pools == [1, 2, 4]
