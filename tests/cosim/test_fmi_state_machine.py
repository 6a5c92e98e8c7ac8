"""The importer against an FMU as strict as the field's strictest (``strict_fmu.c``): it needs the
memory callbacks, logs messages that crash a naive logger, exports no optional functions and
aborts the process on any call the FMI 2.0 state machine forbids in the state it is in. Every
run here must end by a one-line message or normally, never by that abort or another signal.

Independent expectations: x' = -k x (u = 0) has x(t) = exp(-k t); the negative controls show the
FMU really is that strict (fmpy's own defaults crash or are refused on it)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.logs.reader import read_log
from tests.support.strict_fmu import GUID, build

CS, ME = "co-simulation", "model-exchange"


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("strict")
    for variant in ("plain", "serializable", "invalid"):
        build(folder, variant)
    return folder


def scenario(
    folder: Path, interface: str = CS, name: str = "m", stop: float = 2.0, variant: str = "plain", extra: str = ""
) -> Path:
    path = folder / f"{name}-{interface}-{variant}.toml"
    path.write_text(
        f'stop_time = {stop}\nstep = 0.001\n[instances.{name}]\nfmu = "strict-{variant}.fmu"\n'
        f'interface = "{interface}"\n{extra}'
    )
    return path


def frictwin(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *args], capture_output=True, text=True, cwd=cwd, timeout=120
    )


def one_line(proc: subprocess.CompletedProcess, code: int, *fragments: str) -> None:
    assert "strict FMU:" not in proc.stderr, proc.stderr  # the FMU saw a call its state forbids
    assert proc.returncode == code, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("log kept")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], proc.stderr


@pytest.mark.parametrize("interface", [CS, ME])
def test_the_strict_fmu_runs_and_matches_the_exact_solution(fmus, interface):
    log = fmus / f"run-{interface}.mcap"
    proc = frictwin("run", str(scenario(fmus, interface)), "-o", str(log), "--set", "m.k=2", cwd=fmus)
    assert proc.returncode == 0 and "strict FMU:" not in proc.stderr, proc.stderr
    t, x = read_log(log).signal("m.x")
    exact = np.exp(-2.0 * np.asarray(t) / 1e9)  # the log's times are integer nanoseconds
    assert len(t) == 2001
    assert np.max(np.abs(x - exact)) < (1e-14 if interface == CS else 1e-5)


@pytest.mark.parametrize("interface", [CS, ME])
@pytest.mark.parametrize(
    ("fail", "fail_at", "said"),
    [
        (1, 0.0, "initialisation failed: fmi2EnterInitializationMode failed as asked"),
        (2, 0.0, "exitInitializationMode failed at t=0 s: fmi2ExitInitializationMode failed as asked"),
        (3, 0.5, "failed as asked (t=0.5)"),  # an error mid-run: freeInstance, no terminate
        (4, 0.5, "failed as asked (t=0.5)"),  # fatal: no further call at all
        (6, 0.5, "get failed at t=0.5 s: fmi2GetReal failed as asked (t=0.5)"),
    ],
)
def test_every_failure_ends_in_one_line_and_a_legal_clean_up(fmus, interface, fail, fail_at, said):
    log = fmus / f"fail-{interface}-{fail}.mcap"
    proc = frictwin(
        "run",
        str(scenario(fmus, interface)),
        "-o",
        str(log),
        "--set",
        f"m.fail={fail}",
        "--set",
        f"m.fail_at={fail_at}",
        cwd=fmus,
    )
    one_line(proc, 1, "instance 'm' (Strict)", said)


def test_a_discarded_step_without_a_stop_request_is_an_error_and_is_terminated(fmus):
    proc = frictwin(
        "run",
        str(scenario(fmus)),
        "-o",
        str(fmus / "discard.mcap"),
        "--set",
        "m.fail=5",
        "--set",
        "m.fail_at=0.5",
        cwd=fmus,
    )
    one_line(proc, 1, "doStep failed at t=0.5 s: fmi2DoStep failed as asked")


def test_a_refused_instantiation_names_the_instance_the_fmu_and_what_it_logged(fmus):
    proc = frictwin("run", str(scenario(fmus, name="refuse_me")), "-o", str(fmus / "refused.mcap"), cwd=fmus)
    one_line(
        proc,
        2,
        "instances.refuse_me:",
        "strict-plain.fmu could not be instantiated",
        "the instance name refuse_me asks to be refused",
    )


@pytest.mark.parametrize("interface", [CS, ME])
def test_ctrl_c_mid_run_terminates_and_frees_legally(fmus, interface):
    log = fmus / f"interrupted-{interface}.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", str(scenario(fmus, interface, stop=1e5)), "-o", str(log)],
        cwd=fmus,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "strict FMU:" not in err, err
    assert len(read_log(log).signal("m.x")[0]) > 1000  # every sample recorded before the stop is kept


def test_a_declared_capability_without_its_functions_is_refused_at_load(fmus):
    proc = frictwin("run", str(scenario(fmus, variant="serializable")), "-o", str(fmus / "s.mcap"), cwd=fmus)
    one_line(proc, 2, "instance 'm'", 'declares canGetAndSetFMUstate="true" but does not export fmi2GetFMUstate')


def test_an_fmu_failing_the_schema_runs_with_validate_false(fmus):
    refused = frictwin("run", str(scenario(fmus, variant="invalid")), "-o", str(fmus / "v.mcap"), cwd=fmus)
    one_line(
        refused,
        2,
        "instances.m.fmu:",
        "invalid modelDescription.xml",
        "exportedBy",
        "validate = false on the instance runs it anyway",
    )
    log = fmus / "unvalidated.mcap"
    ran = frictwin("run", str(scenario(fmus, variant="invalid", extra="validate = false\n")), "-o", str(log), cwd=fmus)
    assert ran.returncode == 0, ran.stderr
    notes = [line for line in ran.stderr.splitlines() if "schema validation skipped" in line]
    assert len(notes) == 1 and "exportedBy" in notes[0], ran.stderr
    assert "exportedBy" in read_log(log).metadata["frictwin.run"]["m.validation"]
    plain = fmus / "validated.mcap"
    assert frictwin("run", str(scenario(fmus)), "-o", str(plain), cwd=fmus).returncode == 0
    assert np.array_equal(read_log(log).signal("m.x")[1], read_log(plain).signal("m.x")[1])


def test_validate_false_still_refuses_what_a_run_cannot_do_without(tmp_path, fmus):
    import zipfile

    from tests.support.strict_fmu import model_description

    broken = tmp_path / "strict-twice.fmu"
    twice = model_description("invalid").replace('<ScalarVariable name="k"', '<ScalarVariable name="x"')
    with zipfile.ZipFile(broken, "w") as zf:
        zf.writestr("modelDescription.xml", twice)
        zf.write(fmus / "strict.so", "binaries/linux64/strict.so")
    proc = frictwin(
        "run",
        str(scenario(tmp_path, variant="twice", extra="validate = false\n")),
        "-o",
        str(tmp_path / "t.mcap"),
        cwd=tmp_path,
    )
    one_line(proc, 2, "variable 'x' is declared twice")


def test_validate_false_leaves_out_internal_variables_declared_twice(tmp_path, fmus):
    """20-sim's FMI 1.0 exports (the OSP dp-ship demo's DPController) repeat internal names."""
    import zipfile

    from tests.support.strict_fmu import model_description

    scratch = (
        '<ScalarVariable name="scratch" valueReference="{}" causality="local" variability="continuous"><Real/>'
        "</ScalarVariable>"
    )
    twice = model_description("plain").replace(
        "</ModelVariables>", scratch.format(3) + scratch.format(1) + "</ModelVariables>"
    )
    with zipfile.ZipFile(tmp_path / "strict-repeated.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", twice)
        zf.write(fmus / "strict.so", "binaries/linux64/strict.so")
    log = tmp_path / "r.mcap"
    extra = "validate = false\n[record]\nm = ['x', 'scratch']\n"
    proc = frictwin(
        "run",
        str(scenario(tmp_path, variant="repeated", extra=extra)),
        "-o",
        str(log),
        "--set",
        "m.fail_at=0.25",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    said = "internal variable 'scratch' (value reference 1, declared again after value reference 3) left out"
    assert said in proc.stderr
    assert read_log(log).signal("m.scratch")[1][-1] == 0.25  # the first one: value reference 3, fail_at


def test_after_a_fatal_error_the_fmu_is_not_called_again_in_the_process(tmp_path):
    from orchestrator import run_scenario
    from orchestrator.cosim.run.reuse import Session
    from orchestrator.errors import UserError

    build(tmp_path, tag="fatal")  # an FMU of its own: no other test of this process may use it afterwards
    with Session() as session:
        first = run_scenario(scenario(tmp_path), None, sets=["m.fail=4", "m.fail_at=0.1"], session=session)
        assert first.status == "error" and "failed as asked" in first.message
        with pytest.raises(UserError, match="returned fmiFatal earlier in this process"):
            run_scenario(scenario(tmp_path), None, session=session)


@pytest.mark.parametrize("interface", [CS, ME])
def test_a_run_that_ends_well_terminates_every_instance_before_freeing_it(tmp_path, interface, monkeypatch):
    from orchestrator import run_scenario

    freed = tmp_path / "freed"
    monkeypatch.setenv("STRICT_FMU_FREED", str(freed))
    build(tmp_path)
    assert run_scenario(scenario(tmp_path, interface), None).completed
    assert run_scenario(scenario(tmp_path, interface), None, sets=["m.fail=6", "m.fail_at=0.1"]).status == "error"
    assert run_scenario(scenario(tmp_path, interface, stop=0.5), None).completed
    # after the error: freed without terminate, which the standard forbids there
    assert freed.read_text().split() == ["terminated", "other", "terminated"]


def test_after_an_error_a_session_resets_the_instance_for_the_next_run(fmus):
    from orchestrator import run_scenario
    from orchestrator.cosim.run.reuse import Session

    with Session() as session:
        assert run_scenario(scenario(fmus), None, sets=["m.fail=3", "m.fail_at=0.1"], session=session).status == "error"
        again = run_scenario(scenario(fmus), None, session=session)
        assert again.completed and session.reused == 1


# -- negative controls: the FMU is as strict as claimed ------------------------------------


def _instantiate_with(fmus: Path, code: str) -> subprocess.CompletedProcess:
    program = f"""
from fmpy import extract
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from orchestrator.cosim.slaves.library import load
fmu = load(FMU2Slave, guid={GUID!r}, unzipDirectory=extract({str(fmus / "strict-plain.fmu")!r}),
           modelIdentifier="strict", instanceName="a")
{code}
"""
    return subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=60)


def test_control_without_memory_functions_the_fmu_refuses_to_instantiate(fmus):
    proc = _instantiate_with(
        fmus,
        """
callbacks = fmi2CallbackFunctions()
said = []
callbacks.logger = fmi2CallbackLoggerTYPE(lambda *args: said.append(args[4]))
try:
    fmu.instantiate(callbacks=callbacks)
except Exception:
    print(said)
""",
    )
    assert "Missing callback function" in proc.stdout, proc.stderr


def test_control_fmpys_logger_proxy_crashes_on_its_messages(fmus):
    proc = _instantiate_with(fmus, "fmu.instantiate()")
    assert proc.returncode == -signal.SIGSEGV, (proc.returncode, proc.stderr)


def test_control_a_state_machine_violation_aborts(fmus):
    proc = _instantiate_with(
        fmus,
        """
from orchestrator.cosim.slaves import library as fmi_library

class Sink:
    def log(self, category, message):
        pass

fmu.instantiate(callbacks=fmi_library.fmi2_callbacks(Sink(), "a"))
fmu.terminate()  # before initialisation: the state machine forbids it
""",
    )
    assert proc.returncode == -signal.SIGABRT, (proc.returncode, proc.stderr)
    assert "strict FMU: fmi2Terminate called in instantiated" in proc.stderr
