"""An instance's own step through SSP: written as OSP's step size hint, read back as the
instance's step; libcosim (its decimation) runs the exported system as our Jacobi master."""

from __future__ import annotations

import zipfile

import pytest
from lxml import etree

from orchestrator.cosim.run.master import run
from orchestrator.interop import engines, ssp_export, ssp_import
from orchestrator.interop.ssp_format import OSP
from orchestrator.logs.recorder import McapRecorder
from tests.cosim.test_multirate import t1
from tests.interop.test_engines import max_rel, need
from tests.support.rows import Rows


def test_an_ssp_carries_the_instance_step_there_and_back(tmp_path):
    """Exported as OSP's step size hint on the component, imported as the instance's step; the
    imported archive runs as the scenario, bit for bit."""
    archive = ssp_export.export(t1(), tmp_path / "t1.ssp")
    with zipfile.ZipFile(archive) as z:
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    hints = {
        el.getparent().getparent().getparent().get("name"): el.get("value")
        for el in root.iter(f"{{{OSP}}}StepSizeHint")
    }
    assert hints == {"observer": "0.01"}
    back = ssp_import.load(archive)
    assert {n: i.step_ns for n, i in back.instances.items()} == {
        "source": None,
        "plant": None,
        "sensor": None,
        "observer": 10_000_000,
    }
    ours, theirs = Rows(), Rows()
    run(t1(), [ours])
    run(back, [theirs])
    assert theirs.all.tobytes() == ours.all.tobytes()


@pytest.mark.slow
@pytest.mark.engines
def test_libcosim_runs_the_exported_multirate_system_as_our_jacobi_master(tmp_path, record_property):
    """libcosim (its decimation factor from the step size hint) against our master under Jacobi
    with its sampling, on the same FMU files: within 1e-9 of each signal's range."""
    need("libcosim")
    archive = ssp_export.export(t1(coupling="jacobi"), tmp_path / "t1.ssp")
    results = engines.run("libcosim", archive, None)
    assert results.status == "completed", results.message
    theirs = engines.to_log(results, tmp_path / "libcosim.mcap", archive)
    s = ssp_import.load(archive)
    assert s.instances["observer"].step_ns == 10_000_000
    ours = tmp_path / "ours.mcap"
    run(s, [McapRecorder(ours)], sample=engines.SAMPLE["libcosim"])
    diffs = max_rel(theirs, ours)
    record_property("max_rel", max(diffs.values()))
    assert diffs and max(diffs.values()) <= 1e-9, diffs


def test_export_fmu_refuses_an_instance_of_its_own_step_in_one_line(tmp_path):
    """fmpy's FMU container steps every FMU at one step: it could not honour the observer's."""
    from orchestrator.errors import UserError
    from orchestrator.interop.container import export_fmu

    with pytest.raises(UserError, match=r"instances\.observer\.step: the FMU container steps every FMU"):
        export_fmu(t1(), tmp_path / "t1.fmu")
    assert not (tmp_path / "t1.fmu").exists()


def test_export_ssp_says_which_steps_omsimulator_will_not_read(tmp_path):
    import subprocess
    import sys

    from orchestrator.paths import ROOT, SCENARIO_DIR

    text = (SCENARIO_DIR / "t1-sine-ii.toml").read_text()
    scenario = tmp_path / "t1.toml"
    scenario.write_text(text.replace('model = "IIObserverPendulum"', 'model = "IIObserverPendulum"\nstep = 0.01'))
    out = subprocess.run(
        [sys.executable, "-m", "orchestrator", "export-ssp", str(scenario), "-o", str(tmp_path / "t1.ssp")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[1] == (
        "note: own steps as libcosim's step size hints, which OMSimulator does not read: observer (0.01 s)"
    )
    plain = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchestrator",
            "export-ssp",
            str(SCENARIO_DIR / "t1-sine-ii.toml"),
            "-o",
            str(tmp_path / "p.ssp"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert plain.returncode == 0 and "note:" not in plain.stdout
