"""The third-party FMU corpus through ``frictwin run``, against fmpy at the same communication points.

The corpus is ``tests/support/corpus/manifest.toml``: FMUs exported by other tools (FMI 1.0, 2.0 and 3.0,
co-simulation and model exchange) whose files live in ``../shared/third-party-fmus`` (its README
says where each comes from and under which licence); the tests skip when that folder is absent.

Each FMU's file must be the one recorded (sha256). Each interface of each FMU runs through the
command line (a generated one-instance scenario, its ``_in.csv`` as an input table where it has
one) and must do what the manifest expects:

* ``agree``: exit 0, completed (or terminated where the FMU asks to stop), and every compared signal
  within 1e-6 (co-simulation) or 1e-4 (model exchange, CVODE at the manifest's tolerance in both)
  of its max |value| of fmpy's run at frictwin's own communication points
  (``benchmarks.reference_fmus.reference_cs`` / ``reference_me``);
* ``refused``: a non-zero exit before the run, with the manifest's reason in frictwin's line and no
  traceback, for what the FMI standard lets an importer refuse (the manifest says why).

A run killed by a signal fails whatever the manifest says.
"""

from __future__ import annotations

import pytest

from benchmarks.reference_fmus import CORPUS_DIR, load_manifest, measure_corpus, sha256_of, short_line, tool_family

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not CORPUS_DIR.exists(), reason=f"the third-party FMUs are not at {CORPUS_DIR}"),
]

FMUS, SYSTEMS = load_manifest()
CASES = [(fmu, interface) for fmu in FMUS for interface in fmu.interfaces]


def test_the_manifest_describes_a_corpus_as_issue_23_asks():
    """At least 30 FMUs from at least 6 exporting tools, FMI 1.0, 2.0 and 3.0, both interfaces; every
    entry complete, its inputs present, a refusal always with its reason and the standard's ground."""
    assert len({f.id for f in FMUS}) == len(FMUS) >= 30
    tools = {tool_family(f.tool) for f in FMUS if not f.tool.startswith("hand-written")}
    assert len(tools) >= 6, tools
    assert {f.fmi for f in FMUS} == {"1.0", "2.0", "3.0"}
    for fmi in ("1.0", "2.0", "3.0"):
        assert {i for f in FMUS if f.fmi == fmi for i in f.interfaces} == {"cs", "me"}, fmi
    for f in FMUS:
        assert f.licence and f.repo and f.path and len(f.commit) == 40 and f.platform in ("linux64", "x86_64-linux")
        assert set(f.interfaces) <= {"cs", "me"} and f.stop_time > f.start_time and f.step > 0, f.id
        assert not f.inputs or (CORPUS_DIR / f.inputs).is_file(), f.id
        for interface in f.interfaces:
            want = f.expectation(interface)
            assert want.expect in ("agree", "refused"), f.id
            assert want.expect == "agree" or (want.reason and want.standard), f.id


def test_validate_false_is_asked_for_exactly_the_fmus_whose_description_fails_the_schema():
    """``validate = false`` in the manifest where the modelDescription fails the FMI schema (fmpy's
    validating reader, which frictwin's check uses), nowhere else."""
    from fmpy import read_model_description

    failing = set()
    for f in FMUS:
        try:
            read_model_description(str(f.location()), validate=True)
        except Exception:
            failing.add(f.id)
    assert failing == {f.id for f in FMUS if not f.validate}


def test_the_files_are_the_recorded_ones():
    """Every FMU, and every file of a system structure, has the sha256 the manifest records."""
    wrong = [f.id for f in FMUS if sha256_of(f.location()) != f.sha256]
    for system in SYSTEMS:
        for key in ("ssd", "archive"):
            if sha256_of(CORPUS_DIR / system[key]) != system[f"{key}_sha256"]:
                wrong.append(f"{system['id']} {key}")
        components = {f.id: f for f in FMUS}
        wrong += [
            f"{system['id']}: {name}"
            for name, fid in system["components"].items()
            if not components[fid].file.startswith(system["folder"] + "/")
        ]
    assert not wrong


@pytest.mark.parametrize(("fmu", "interface"), CASES, ids=[f"{f.id}-{i}" for f, i in CASES])
def test_runs_as_the_manifest_expects(fmu, interface, tmp_path):
    if fmu.needs_compile:
        pytest.skip("its binary would have to be compiled from the FMU's sources")
    row = measure_corpus(fmu, interface, tmp_path)
    said = short_line(row.line)
    assert row.returncode is None or row.returncode >= 0, f"killed by signal {-row.returncode}: {said}"
    want = fmu.expectation(interface)
    if want.expect == "refused":
        assert row.verdict == "refused", f"expected a refusal ({want.reason!r}), got {row.verdict}: {said}"
        assert want.reason in row.line, f"refused, but not for {want.reason!r}: {said}"
        assert row.returncode > 0
    else:
        worst = "" if row.max_diff is None else f" (max rel. diff. {row.max_diff:.2e})"
        assert row.verdict == "agrees", f"{row.verdict}: {said}{worst}"
