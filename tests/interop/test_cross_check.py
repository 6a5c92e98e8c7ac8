"""``frictwin export-cross-check``: the vendor tree passes fmpy's cross-check validation, and fmpy
simulating each FMU under the cross-check rules reproduces its ``_ref.csv``."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import read_csv, validate_repo, validate_test_fmu
from fmpy.util import read_ref_opt_file

from components import load
from orchestrator.interop.cross_check import export
from orchestrator.paths import ROOT


def simulate_as_the_cross_check_does(folder) -> tuple[str | None, dict[str, float]]:
    """fmpy.cross_check's own simulate(): the _ref.opt's step and stop time, the _in.csv, the
    _ref.csv's columns; then its validate_result, and the largest deviation per signal over its
    range (at an event time fmpy records the value before the event first)."""
    model = folder.name
    kind = "ModelExchange" if folder.parts[-5] == "me" else "CoSimulation"
    opt = read_ref_opt_file(folder / f"{model}_ref.opt")
    reference = read_csv(folder / f"{model}_ref.csv")
    inputs = folder / f"{model}_in.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's deprecated ndimage.filters, imported by fmpy
        result = simulate_fmu(
            str(folder / f"{model}.fmu"),
            fmi_type=kind,
            validate=False,
            step_size=opt["StepSize"],
            stop_time=opt["StopTime"],
            input=read_csv(inputs) if inputs.exists() else None,
            output=list(reference.dtype.names[1:]),
        )
        problem = validate_result(result, reference, opt["StartTime"], opt["StopTime"])
    t = result["time"]
    first = np.concatenate(([True], np.diff(t) > 0))
    deviations = {}
    for name in reference.dtype.names[1:]:
        y = np.interp(reference["time"], t[first], result[name][first])
        deviations[name] = float(np.max(np.abs(y - reference[name])) / (np.ptp(reference[name]) or 1.0))
    return problem, deviations


def check_tree(tree) -> None:
    fmus, _, problems = validate_repo(str(tree))
    assert problems == [] and fmus > 0
    for folder in sorted((tree / "fmus" / "3.0").glob("*/*/*/*/*")):  # validate_repo skips FMI 3.0
        assert validate_test_fmu(str(folder)) == []
    for folder in sorted((tree / "fmus").glob("*/*/*/*/*/*")):
        assert {p.name for p in folder.iterdir()} >= {"ReadMe.md", "LICENSE.txt", f"{folder.name}_ref.opt"}
        problem, deviations = simulate_as_the_cross_check_does(folder)
        assert problem is None, (folder, problem)
        me = folder.parts[-5] == "me"
        if not me:  # the same FMU and inputs as our run: the same values
            assert max(deviations.values()) < 1e-9, (folder, deviations)
        else:  # another importer's CVODE: the states
            states = {v.name for v in load(folder.name).continuous_states}
            assert max(d for n, d in deviations.items() if n in states) < 1e-7, (folder, deviations)


def test_cross_check_tree_of_a_plant_and_an_observer(tmp_path):
    written = export(tmp_path, (2,), ["Pendulum", "IIObserverPendulum", "AdaptiveTrackingController"])
    assert sorted(str(p.relative_to(tmp_path / "fmus")).split(os.sep)[:2] + [p.name] for p in written) == sorted(
        [
            ["2.0", "cs", "Pendulum"],
            ["2.0", "me", "Pendulum"],
            ["2.0", "cs", "IIObserverPendulum"],
            ["2.0", "cs", "AdaptiveTrackingController"],
        ]
    )
    check_tree(tmp_path)


@pytest.mark.slow
def test_export_cross_check_command_writes_a_valid_tree(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "orchestrator", "export-cross-check", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert "30 FMUs" in done.stdout
    check_tree(tmp_path)
