"""The table FMU (issue 9) that ``export-ssp`` and ``export-fmu`` write for input tables: alone in
fmpy against the table, inside an exported SSP through our master and fmpy, inside the container
FMU, and what it cannot hold refused in one line.

Independent expectations: the table's own values (linear or held, events as a repeated time) and
the TOML run of the same system; logs read with the mcap library and json alone.
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_fmus import Run, frictwin_run, read_mcap
from orchestrator.cli import main
from tests.cosim.test_tables import ONE, refused, write_csv

FMU_ROWS = [
    [0.0, 0.0, 0.1, 1, -5, 2**40, "true", 1],
    [0.37, 2.5, 0.7, 2, 7, 2**63 - 1, "false", 2],
    [0.6, -1.0, 0.3, 3, 1, 0, "false", 1],
    [0.6, 99.0, 0.9, 9, 9, 9, "false", 1],
    [0.6, 4.0, 0.4, 4, 2, 5, "true", 2],
    [1.0, 1.0, 0.5, 5, 3, 6, "true", 1],
]
FMU_TYPES = {"k": "Int32", "i8": "Int8", "big": "Int64", "b": "Boolean", "e": "Enumeration", "f": "Float32"}


def table_instance(tmp: Path, fmi: int, interpolation: str):
    from orchestrator.cosim.run.scenario import Instance

    header = ["time", "u", "f", "k", "i8", "big", "b", "e"]
    rows = [r if fmi == 3 else [*r[:5], 7, *r[6:]] for r in FMU_ROWS]  # FMI 2.0: 32-bit integers
    write_csv(tmp / "fmu.csv", header, rows)
    return Instance("tab", table=tmp / "fmu.csv", interpolation=interpolation, types=dict(FMU_TYPES))


@pytest.mark.parametrize("interpolation", ["linear", "hold"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_the_table_fmu_alone_in_fmpy_equals_the_table(fmi, interpolation, tmp_path):
    """fmpy's simulate_fmu of the exported table FMU, at 10 ms (the 0.37 breakpoint between
    points, the event at 0.6 on one): every output equals what the master samples, exactly."""
    from fmpy import read_model_description, simulate_fmu
    from fmpy.validation import validate_fmu

    from orchestrator.cosim.slaves.table import TableSlave
    from orchestrator.interop.table_fmu.builder import table_fmu

    inst = table_instance(tmp_path, fmi, interpolation)
    path, md = table_fmu(inst, fmi, out_dir=tmp_path)
    assert validate_fmu(str(path)) == []
    names = {v.name: v.type for v in read_model_description(str(path)).modelVariables if v.causality == "output"}
    expect = (
        {"u": "Float64", "f": "Float32", "k": "Int32", "i8": "Int8", "big": "Int64", "b": "Boolean", "e": "Enumeration"}
        if fmi == 3
        else {
            "u": "Real",
            "f": "Real",
            "k": "Integer",
            "i8": "Integer",
            "big": "Integer",
            "b": "Boolean",
            "e": "Enumeration",
        }
    )
    assert names == expect
    with zipfile.ZipFile(path) as z:
        assert {"resources/table.csv", "resources/table.cfg", "sources/ft_table.c"} <= set(z.namelist())
    result = simulate_fmu(str(path), start_time=0.0, stop_time=1.0, output_interval=0.01, output=list(names))
    slave = TableSlave(
        "tab",
        inst.table,
        "x",
        start_ns=0,
        step_ns=10_000_000,
        n_steps=100,
        interpolation=interpolation,
        types=inst.types,
    )
    assert len(result) == 101
    for name in names:
        ours = slave.samples[name]
        assert np.array_equal(result[name].astype(ours.dtype), ours), (name, result[name][:40], ours[:40])
    if interpolation == "linear":
        assert result["u"][37] == 2.5 and result["u"][60] == 4.0 and result["u"][20] == pytest.approx(2.5 * 20 / 37)


SYSTEM = """name = "tables-ssp"
stop_time = 1.0
step = 0.01
connections = ["lin.u -> plant.u", "plant.x1 -> sensor.x", "held.u -> probe.x"]
[instances.lin]
table = "fmu.csv"
types = { k = "Int32", i8 = "Int8", big = "Int64", b = "Boolean", e = "Enumeration", f = "Float32" }
[instances.held]
table = "fmu.csv"
interpolation = "hold"
types = { k = "Int32", i8 = "Int8", big = "Int64", b = "Boolean", e = "Enumeration", f = "Float32" }
[instances.plant]
model = "Pendulum"
[instances.sensor]
model = "Sensor"
[instances.probe]
model = "Sensor"
"""


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_exported_ssp_through_our_master_equals_the_toml_run(fmi, tmp_path):
    """Two table instances (linear, held) drive a Pendulum and a Sensor; the
    SSP archive (table FMUs, FMI 2.0 or 3.0) run by our master gives every message of the TOML
    run, byte for byte (integer columns are Int32 in FMI 2.0's table FMU: the same JSON)."""
    table_instance(tmp_path, fmi, "linear")
    text = SYSTEM if fmi == 3 else SYSTEM.replace('big = "Int64"', 'big = "Int32"')
    (tmp_path / "s.toml").write_text(text)
    (tmp_path / "toml").mkdir()
    shutil.copy(tmp_path / "fmu.csv", tmp_path / "toml")
    toml = frictwin_run(text, tmp_path / "toml")
    assert toml.returncode == 0, toml.stderr
    archive = tmp_path / "s.ssp"
    assert main(["export-ssp", str(tmp_path / "s.toml"), "-o", str(archive), "--fmi", str(fmi)]) == 0
    with zipfile.ZipFile(archive) as z:
        assert {"resources/table-lin.fmu", "resources/table-held.fmu"} <= set(z.namelist())
    log = tmp_path / "ssp.mcap"
    assert main(["run", str(archive), "-o", str(log)]) == 0
    ssp = read_mcap(log, Run(0, "", ""))
    for topic in ("/lin", "/held", "/plant", "/sensor", "/probe"):
        assert ssp.messages[topic] == toml.messages[topic], topic
    assert ssp.metadata["frictwin.run"]["lin.fmi_version"] == f"{fmi}.0"


@pytest.mark.slow
def test_fmpy_simulate_ssp_runs_the_exported_tables_as_our_master_does_under_jacobi(tmp_path):
    """fmpy's simulate_ssp (FMI 2.0, Jacobi) of the same archive: every signal equals our master's
    Jacobi run of it at every common communication point."""
    from orchestrator.interop.engines.fmpy_ssp import run as fmpy_ssp

    table_instance(tmp_path, 2, "linear")
    (tmp_path / "s.toml").write_text(SYSTEM.replace('big = "Int64"', 'big = "Int32"'))
    archive = tmp_path / "s.ssp"
    assert main(["export-ssp", str(tmp_path / "s.toml"), "-o", str(archive)]) == 0
    log = tmp_path / "jacobi.mcap"
    assert main(["run", str(archive), "-o", str(log), "--coupling", "jacobi"]) == 0
    ours = read_mcap(log, Run(0, "", ""))
    theirs = fmpy_ssp(archive)
    assert {"lin.u", "lin.b", "lin.e", "held.u", "probe.y", "sensor.y"} <= set(theirs.values), theirs.message
    rows = {int(t): i for i, t in enumerate(ours.times_ns["/lin"])}
    common = [(rows[int(t)], j) for j, t in enumerate(theirs.times_ns) if int(t) in rows]
    assert len(common) >= 99
    for signal, values in theirs.values.items():
        inst, name = signal.split(".", 1)
        mine = np.array([float(ours.messages[f"/{inst}"][i][name]) for i, _ in common])
        np.testing.assert_allclose(mine, values[[j for _, j in common]], rtol=1e-12, atol=0, err_msg=signal)


def test_export_refuses_what_the_table_fmu_cannot_hold_in_one_line(tmp_path):
    (tmp_path / "t.csv").write_text("time,s,u\n0,a,1\n1,b,2\n")
    assert "instances.src.table: " in refused(tmp_path, ONE, command="export-ssp")
    assert "column 's' is a String; the table FMU holds numbers and Booleans only" in refused(
        tmp_path, ONE, command="export-ssp"
    )
    (tmp_path / "t.csv").write_text("time,k\n0,1\n1,1099511627776\n")
    wide = ONE + 'types = { k = "Int64" }\n'
    assert "column 'k' (Int64): 1099511627776 does not fit FMI 2.0's 32-bit Integer (export with --fmi 3)" in refused(
        tmp_path, wide, command="export-ssp"
    )
    assert main(["export-ssp", str(tmp_path / "bad.toml"), "-o", str(tmp_path / "ok.ssp"), "--fmi", "3"]) == 0
    assert "the table ends at 1.0 s; it must cover the run from 0.0 to 2.0 s" in refused(
        tmp_path, wide, "--stop-time", "2", "--fmi", "3", command="export-ssp"
    )


def test_a_table_in_the_fmu_container_export(tmp_path):
    """``export-fmu`` nests the table FMU too: fmpy's simulate_fmu of the container gives the run."""
    from fmpy import simulate_fmu

    (tmp_path / "t.csv").write_text("time,u\n0,0\n0.5,1\n0.5,2\n1,0\n")
    text = (
        ONE.replace("[instances.src]", 'connections = ["src.u -> sensor.x"]\n[instances.src]')
        + '[instances.sensor]\nmodel = "Sensor"\n'
    )
    (tmp_path / "s.toml").write_text(text)
    assert main(["export-fmu", str(tmp_path / "s.toml"), "-o", str(tmp_path / "s.fmu")]) == 0
    result = simulate_fmu(str(tmp_path / "s.fmu"), stop_time=1.0, output_interval=0.1)
    (tmp_path / "run").mkdir()
    shutil.copy(tmp_path / "t.csv", tmp_path / "run")
    run = frictwin_run(text, tmp_path / "run")
    assert result["sensor.y"].tolist() == run.values("y", "/sensor") == run.values("u", "/src")
    assert run.values("u", "/src")[5] == 2.0
