"""Algebraic loops under ordered coupling, on two Reference Feedthrough FMUs (y = u, direct
feedthrough, state get/set) joined both ways through connections' factors and offsets:
u_b = a·y_a + b and u_a = c·y_b + d, so y_a = (c b + d) / (1 − a c) and y_b = a·y_a + b; a c = 1
has no solution (the loop fails), an FMU declaring no state get/set is refused at planning."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator import run_scenario
from orchestrator.cosim.run import kernel
from orchestrator.cosim.run import scenario as sc
from orchestrator.errors import UserError
from orchestrator.logs.reader import read_log
from orchestrator.paths import ROOT
from tests.support.hostile import frictwin

REF = ROOT.parent / "shared" / "reference-fmus"
pytestmark = pytest.mark.skipif(not REF.exists(), reason=f"the Reference FMUs are not at {REF}")
OUT, IN = "Float64_continuous_output", "Float64_continuous_input"


def loop(a: float, b: float, c: float, d: float, fmu_a: Path | None = None, fmu_b: Path | None = None, **top) -> dict:
    return {
        "name": "loop",
        "stop_time": 0.05,
        "step": 0.01,
        **top,
        "instances": {
            "fa": {"fmu": str(fmu_a or REF / "fmi2" / "Feedthrough.fmu")},
            "fb": {"fmu": str(fmu_b or REF / "fmi3" / "Feedthrough.fmu"), "fmi_version": 3},
        },
        "connections": [
            {"from": f"fa.{OUT}", "to": f"fb.{IN}", "factor": a, "offset": b},
            {"from": f"fb.{OUT}", "to": f"fa.{IN}", "factor": c, "offset": d},
        ],
        "record": {"fa": [OUT], "fb": [OUT]},
    }


def write(tmp: Path, data: dict) -> Path:
    def value(v):
        return repr(v) if not isinstance(v, str) else f'"{v}"'

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict | list)]
    conns = ", ".join("{ " + ", ".join(f"{k} = {value(v)}" for k, v in c.items()) + " }" for c in data["connections"])
    lines.append(f"connections = [{conns}]")
    for name, inst in data["instances"].items():
        lines += [f"[instances.{name}]"] + [f"{k} = {value(v)}" for k, v in inst.items()]
    path = tmp / "loop.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(("a", "b", "c", "d"), [(0.5, 1.0, -3.0, 2.0), (0.25, -1.0, 0.8, 0.3)])
def test_a_loop_converges_to_its_analytic_solution(tmp_path, a, b, c, d):
    """|a c| = 1.5 (plain fixed-point iteration diverges; Aitken's relaxation converges) and 0.2."""
    run = run_scenario(sc.from_dict(loop(a, b, c, d)), tmp_path / "l.mcap")
    assert run.status == "completed", run.message
    log = read_log(tmp_path / "l.mcap")
    y_a = (c * b + d) / (1 - a * c)
    t, ya = log.signal(f"fa.{OUT}")
    _, yb = log.signal(f"fb.{OUT}")
    assert len(t) == 6
    np.testing.assert_allclose(ya, y_a, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(yb, a * y_a + b, rtol=1e-10, atol=1e-10)
    result = log.result
    # one tear input; a linear residual: the guess, a plain step, then Aitken's secant hits the root
    assert int(result["loop_points"]) == 7  # the initial exchange and the 6 communication points
    assert 1 <= int(result["loop_iterations_max"]) <= 4
    assert int(result["loop_iterations"]) <= 7 * 4


def test_the_kernel_declines_a_loop_and_the_python_loop_says_why(tmp_path, caplog):
    caplog.set_level("DEBUG", logger="orchestrator")
    run = run_scenario(sc.from_dict(loop(0.5, 1.0, -3.0, 2.0)), tmp_path / "l.mcap")
    assert run.status == "completed"
    said = caplog.text
    assert "stepping: python (an algebraic loop, solved by iteration)" in said or not kernel.library()
    assert f"algebraic loop fa.{IN}: 7 points solved" in said


def test_a_loop_without_a_solution_fails_the_run_naming_its_variables_and_residual(tmp_path):
    """a c = 1, b + d ≠ 0: y_a = y_a + 1 has no solution; the run fails at its first point."""
    path = write(tmp_path, loop(1.0, 1.0, 1.0, 0.0, loop_iterations=20))
    proc = frictwin("run", path, "-o", tmp_path / "l.mcap")
    assert proc.returncode == 1, proc.stderr
    said = [line for line in proc.stderr.splitlines() if "did not converge" in line]
    assert len(said) == 1 and "traceback" not in proc.stderr.lower()
    assert f"the algebraic loop of fa.{IN} did not converge at t=0 s: residual" in said[0]
    assert "after 20 iterations" in said[0] and "loop_iterations = 20" in said[0]
    log = read_log(tmp_path / "l.mcap")
    assert log.finished and log.status == "error"
    residual = float(said[0].split("residual ")[1].split()[0])
    assert residual > 1e-10


def test_too_few_iterations_fail_and_three_suffice_for_a_linear_loop(tmp_path):
    """The guess, a plain step, Aitken's secant step: the root of a linear residual."""
    run = run_scenario(sc.from_dict(loop(0.5, 1.0, -3.0, 2.0, loop_iterations=2)), tmp_path / "a.mcap")
    assert run.status == "error" and "did not converge at t=0 s" in run.message and "after 2 iterations" in run.message
    run = run_scenario(sc.from_dict(loop(0.5, 1.0, -3.0, 2.0, loop_iterations=3)), tmp_path / "b.mcap")
    assert run.status == "completed", run.message


@pytest.mark.parametrize(
    ("instance", "fmi", "flag"), [("fa", 2, "canGetAndSetFMUstate"), ("fb", 3, "canGetAndSetFMUState")]
)
def test_an_fmu_without_state_get_and_set_is_refused_naming_it(tmp_path, instance, fmi, flag):
    """Either instance of the loop: fa holds its tear input, fb does not (it is saved all the same)."""
    plain = tmp_path / "Feedthrough-nostate.fmu"
    with zipfile.ZipFile(REF / f"fmi{fmi}" / "Feedthrough.fmu") as src, zipfile.ZipFile(plain, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                assert f'{flag}="true"'.encode() in data
                data = data.replace(f'{flag}="true"'.encode(), f'{flag}="false"'.encode())
            dst.writestr(item, data)
    fmus = {"fmu_a" if instance == "fa" else "fmu_b": plain}
    with pytest.raises(UserError) as err:
        run_scenario(sc.from_dict(loop(0.5, 1.0, -3.0, 2.0, **fmus)), tmp_path / "l.mcap")
    text = str(err.value)
    assert "\n" not in text and "algebraic loop (direct feedthrough cycle)" in text
    assert f"instance '{instance}'" in text and flag.lower() in text.lower()  # the slaves spell it as FMI 2.0 does
    # Jacobi coupling still runs it as a one-step delay
    run = run_scenario(sc.from_dict(loop(0.5, 1.0, -3.0, 2.0, coupling="jacobi", **fmus)), tmp_path / "j.mcap")
    assert run.status == "completed"


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("loop_tolerance", 0, "loop_tolerance: expected a positive number, got 0"),
        ("loop_tolerance", "x", "loop_tolerance: expected a positive number"),
        ("loop_iterations", 0, "loop_iterations: expected a positive integer, got 0"),
        ("loop_iterations", 2.5, "loop_iterations: expected an integer, got 2.5"),
    ],
)
def test_invalid_loop_fields_are_refused_in_one_line(field, value, says):
    with pytest.raises(UserError, match=says):
        sc.from_dict(loop(0.5, 1.0, -3.0, 2.0, **{field: value}))
