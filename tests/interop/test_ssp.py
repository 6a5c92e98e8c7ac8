"""SSP export/import and the one-FMU container, against the standard's XSD, fmpy's own SSP reader,
hand-computed values and our master's runs of the same scenarios."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.errors import UserError
from orchestrator.interop import ssp_export, ssp_format, ssp_import
from orchestrator.paths import FMU_DIR, ROOT, SCENARIO_DIR

T1 = SCENARIO_DIR / "t1-sine-ii.toml"
T2 = SCENARIO_DIR / "t2-tracking-ii.toml"


class Capture(Observer):
    def begin(self, info):
        self.columns = {inst: dict(cols) for inst, cols in info.columns.items()}
        self.chunks = []

    def samples(self, times_ns, values):
        self.chunks.append((times_ns.copy(), values.copy()))

    def end(self, result):
        self.result = result
        self.t_ns = np.concatenate([t for t, _ in self.chunks])
        self.all = np.concatenate([v for _, v in self.chunks])

    def __getitem__(self, spec: str) -> np.ndarray:
        inst, var = spec.split(".")
        return self.all[:, self.columns[inst][var]]


def simulate(s: sc.Scenario, **kw) -> Capture:
    cap = Capture()
    run(s, [cap], **kw)
    return cap


def short(path: Path, seconds: float = 2.0, **overrides) -> sc.Scenario:
    s = sc.load(path)
    sc.apply_overrides(s, stop_time=seconds, **overrides)
    return s


@pytest.mark.parametrize("fmi,version", [(2, "1.0"), (3, "2.0")])
def test_exported_ssd_and_ssv_validate_against_the_standard(tmp_path, fmi, version):
    archive = ssp_export.export(sc.load(T2), tmp_path / "t2.ssp", fmi=fmi)
    with zipfile.ZipFile(archive) as z:
        names = set(z.namelist())
        ssd = z.read("SystemStructure.ssd")
        ssvs = {n: z.read(n) for n in names if n.endswith(".ssv")}
        fmu_version = {
            n: etree.fromstring(zipfile.ZipFile(z.open(n)).read("modelDescription.xml")).get("fmiVersion")
            for n in names
            if n.endswith(".fmu")
        }
    assert ssp_format.validate(ssd, version) == []
    assert ssvs and all(ssp_format.validate(x, version, "SystemStructureParameterValues") == [] for x in ssvs.values())
    root = etree.fromstring(ssd)
    assert root.get("version") == version
    assert set(fmu_version.values()) == {f"{fmi}.0"} and len(fmu_version) == 5
    osp = root.find(f".//{{{ssp_format.OSP}}}FixedStepAlgorithm")
    assert osp.get("baseStepSize") == "0.001" and osp.getparent().tag == f"{{{ssp_format.OSP}}}Algorithm"
    assert root.nsmap["osp"] == ssp_format.OSP  # libcosim reads the annotation only with xmlns:osp on the root
    # the schema is not a rubber stamp: a component without a name is refused
    broken = ssd.replace(b'<ssd:Component name="plant"', b"<ssd:Component")
    assert any("name" in p for p in ssp_format.validate(broken, version))
    if version == "2.0":  # and SSP 1.0's schema refuses version="2.0"
        assert ssp_format.validate(ssd, "1.0")


def test_fmpy_reads_our_archive_with_its_own_schema_and_parser(tmp_path):
    from fmpy.ssp.ssd import read_ssd, read_ssv

    archive = ssp_export.export(sc.load(T1), tmp_path / "t1.ssp")
    ssd = read_ssd(str(archive))  # validates against fmpy's bundled SSP 1.0 XSD
    assert [c.name for c in ssd.system.elements] == ["source", "plant", "sensor", "observer"]
    assert {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections} == {
        ("source", "u", "plant", "u"),
        ("plant", "x1", "sensor", "x"),
        ("sensor", "y", "observer", "y"),
        ("source", "u", "observer", "u"),
    }
    params = {
        p.name: (p.type, float(p.value)) for p in read_ssv(str(archive), resource="resources/params.ssv").parameters
    }
    assert params["source.kind"] == ("Integer", 0) and params["source.A"] == ("Real", 25.0)
    assert params["observer.k1"] == ("Real", 1.0) and len(params) == 8


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", ["t1-sine-ii", "t2-tracking-ii"])
def test_an_exported_archive_runs_exactly_like_its_scenario(tmp_path, name, fmi):
    toml = short(SCENARIO_DIR / f"{name}.toml")
    for inst in toml.instances.values():
        inst.fmi_version = fmi
    archive = ssp_export.export(toml, tmp_path / "s.ssp", fmi=fmi)
    back = ssp_import.load(archive)
    assert (back.step_ns, back.stop_ns, back.coupling, back.seed) == (toml.step_ns, toml.stop_ns, "ordered", 1)
    assert {k: v.parameters for k, v in back.instances.items()} == {k: v.parameters for k, v in toml.instances.items()}
    a, b = simulate(toml), simulate(back)
    assert a.result.completed and b.result.completed
    assert a.columns == b.columns and np.array_equal(a.all, b.all)


FOREIGN_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" name="foreign" version="1.0">
  <ssd:System name="foreign">
    <ssd:ParameterBindings>{system_binding}</ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="src" source="./resources/SignalSource.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="mine"><ssv:Parameters>
            <ssv:Parameter name="kind"><ssv:Integer value="2"/></ssv:Parameter>
            <ssv:Parameter name="A"><ssv:Real value="7"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="sen" type="application/x-fmu-sharedlibrary" source="resources/Sensor.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding source="resources/sen.ssv" prefix="sen."/></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="src" startConnector="u" endElement="sen" endConnector="x">
        <ssc:LinearTransformation factor="2" offset="1"/>
      </ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="0.01"/>
</ssd:SystemStructureDescription>
"""
SEN_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="mine">
  <ssv:Parameters><ssv:Parameter name="sen.quantum"><ssv:Real value="0.5"/></ssv:Parameter>
  <ssv:Parameter name="other.quantum"><ssv:Real value="9"/></ssv:Parameter></ssv:Parameters>
</ssv:ParameterSet>
"""


def foreign_archive(path: Path, system_binding: str = "", ssd: str | None = None) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd or FOREIGN_SSD.format(system_binding=system_binding))
        z.writestr("resources/sen.ssv", SEN_SSV)
        for model in ("SignalSource", "Sensor"):
            z.write(FMU_DIR / "fmi2" / f"{model}.fmu", f"resources/{model}.fmu")
    return path


def test_a_foreign_archive_with_bindings_and_a_linear_transformation(tmp_path):
    """Inline component binding (A = 7, constant), a prefixed .ssv (quantum 0.5), factor 2, offset 1:
    sen.x = 2*7 + 1 = 15 and sen.y = 15 quantised to 0.5 = 15; a system-level binding overrides."""
    s = ssp_import.load(foreign_archive(tmp_path / "f.ssp"))
    assert s.instances["src"].parameters == {"kind": 2, "A": 7.0}
    assert s.instances["sen"].parameters == {"quantum": 0.5}
    assert s.step_ns == 1_000_000 and s.stop_ns == 10_000_000  # the FMUs' default experiment step
    s.record = {"src": ["u"], "sen": ["x", "y"]}
    cap = simulate(s)
    assert np.all(cap["src.u"] == 7.0) and np.all(cap["sen.x"] == 15.0) and np.all(cap["sen.y"] == 15.0)
    override = (
        '<ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" name="sys">'
        '<ssv:Parameters><ssv:Parameter name="src.A"><ssv:Real value="7.2"/></ssv:Parameter>'
        "</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>"
    )
    s = ssp_import.load(foreign_archive(tmp_path / "g.ssp", override))
    s.record = {"sen": ["x", "y"]}
    cap = simulate(s)
    assert np.allclose(cap["sen.x"], 15.4, rtol=0, atol=1e-12) and np.all(cap["sen.y"] == 15.5)


def test_frictwin_run_takes_an_ssp_archive_and_attaches_it_as_a_scenario(tmp_path):
    import tomllib

    from orchestrator.logs.reader import read_log

    archive = ssp_export.export(short(T1, seconds=1.0), tmp_path / "t1.ssp")
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", archive, "-o", tmp_path / "t1.mcap", "--coupling", "jacobi"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    log = read_log(tmp_path / "t1.mcap")
    assert log.run["coupling"] == "jacobi" and log.run["scenario"] == "t1-sine-ii"
    assert len(log.topic("observer").times_ns) == 1001
    scenario = tomllib.loads(log.attachments[0].data.decode())
    assert scenario["connections"][0] == {"from": "source.u", "to": "plant.u"}
    assert scenario["instances"]["observer"]["parameters"]["k1"] == 1.0


def test_bad_archives_are_one_line_errors_naming_the_place(tmp_path):
    not_zip = tmp_path / "nozip.ssp"
    not_zip.write_text("no")
    empty = tmp_path / "empty.ssp"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("readme.txt", "")
    cases = [
        (tmp_path / "missing.ssp", "missing.ssp: no such SSP archive"),
        (not_zip, "nozip.ssp: not an SSP archive (not a zip file)"),
        (empty, "empty.ssp: not an SSP archive (no SystemStructure.ssd)"),
        (
            foreign_archive(
                tmp_path / "fmu.ssp",
                ssd=FOREIGN_SSD.format(system_binding="").replace("resources/Sensor.fmu", "resources/Sensr.fmu"),
            ),
            "Component 'sen': its FMU 'resources/Sensr.fmu' is not",
        ),
        (
            foreign_archive(
                tmp_path / "map.ssp",
                ssd=FOREIGN_SSD.format(system_binding="").replace(
                    '<ssc:LinearTransformation factor="2" offset="1"/>', "<ssc:BooleanMappingTransformation/>"
                ),
            ),
            "Connection 1 (src.u -> sen.x): BooleanMappingTransformation is not supported",
        ),
        (
            foreign_archive(
                tmp_path / "conn.ssp",
                ssd=FOREIGN_SSD.format(system_binding="").replace('endConnector="x"', 'endConnector="z"'),
            ),
            "Connection 1 (src.u -> sen.z): sen (Sensor) has no input 'z'",
        ),
        (
            foreign_archive(
                tmp_path / "par.ssp",
                ssd=FOREIGN_SSD.format(system_binding="").replace('<ssv:Real value="7"/>', '<ssv:Real value="seven"/>'),
            ),
            "parameter A: 'seven' is not a number",
        ),
    ]
    for path, expected in cases:
        proc = subprocess.run(
            [sys.executable, "-m", "orchestrator", "run", path, "-o", tmp_path / "x.mcap"],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, (path, proc.stderr)
        assert expected in lines[0] and str(path.name) in lines[0], (expected, lines[0])


def test_export_refuses_what_ssp_cannot_say(tmp_path):
    s = short(T1)
    s.connections[1].noise_variance = 1e-6
    with pytest.raises(UserError, match=r"connections\[1\]: noise_variance and quantum .* no SSP equivalent"):
        ssp_export.export(s, tmp_path / "x.ssp")
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "export-ssp", T1, "-o", tmp_path / "x.zip"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2 and "-o " in proc.stderr and "must be a .ssp file" in proc.stderr


def test_the_system_as_one_fmu_validates_and_matches_the_master(tmp_path):
    """The container FMU in fmpy's simulate_fmu against our master's ordered run, also with a
    parameter changed on the container's side and on ours; the connections listed backwards
    show that the container follows the feedthrough order, not the listed one."""
    from fmpy import read_model_description, simulate_fmu
    from fmpy.validation import validate_fmu

    s = short(T2, seconds=3.0)
    s.connections.reverse()
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "export-fmu", T2, "-o", tmp_path / "t2.fmu", "--stop-time", "3"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    from orchestrator.interop.container import export_fmu

    fmu = export_fmu(s, tmp_path / "t2-reversed.fmu")
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    assert {v.name for v in md.modelVariables if v.causality == "output"} == {
        "reference.xd",
        "reference.xd_dot",
        "reference.xd_ddot",
        "plant.x1",
        "plant.x2",
        "plant.u_applied",
        "sensor.y",
        "observer.x2_hat",
        "observer.theta1_hat",
        "observer.theta2_hat",
        "controller.u",
    }
    assert variables["controller.kv"].causality == "parameter" and float(variables["controller.kv"].start) == 1100
    assert float(variables["plant.vartheta"].start) == 330.0
    runs = {}
    for kv in (1100.0, 900.0):
        result = simulate_fmu(
            str(fmu), stop_time=3.0, output_interval=1e-3, start_values={} if kv == 1100.0 else {"controller.kv": kv}
        )
        runs[kv] = cap = simulate(short(T2, seconds=3.0, sets=[f"controller.kv={kv}"]))
        assert len(result) == len(cap.t_ns) == 3001
        for name in result.dtype.names[1:]:
            ours = cap[name]
            assert np.max(np.abs(result[name] - ours)) <= 1e-9 * np.max(np.abs(ours)), name
    assert np.max(np.abs(runs[900.0]["plant.x1"] - runs[1100.0]["plant.x1"])) > 1e-4  # kv reached the controller


NS = {"ssd": ssp_format.SSD, "ssc": ssp_format.SSC, "oms": ssp_format.OMS, "frictwin": ssp_format.FRICTWIN}


def test_the_export_names_by_identifiers_and_writes_units_and_annotations_where_tools_read_them(tmp_path):
    """Identifiers for the system (the scenario's name in the descriptions and our annotation);
    OMSimulator's annotation first in the system's, ours after it, none at the top level (its schema
    check refuses one there); every real connector's unit as its FMU declares it (fmpy's reading),
    defined in ssd:Units as the FMU defines it."""
    from fmpy import read_model_description

    archive = ssp_export.export(sc.load(T2), tmp_path / "t2.ssp")
    root = etree.fromstring(zipfile.ZipFile(archive).read("SystemStructure.ssd"))
    system = root.find("ssd:System", NS)
    assert (root.get("name"), system.get("name"), root.get("description")) == ("t2_tracking_ii",) * 2 + (
        "t2-tracking-ii",
    )
    assert root.find("ssd:Annotations", NS) is None
    notes = system.findall("ssd:Annotations/ssc:Annotation", NS)
    assert [n.get("type") for n in notes] == ["org.openmodelica", "org.frictwin.scenario"]
    master = notes[0].find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert (master.get("description"), master.get("stepSize"), master.get("relativeTolerance")) == (
        "oms-ma",
        "0.001",
        "1e-10",  # our FMUs' default tolerance, which our master leaves them
    )
    assert notes[1].find("frictwin:Scenario", NS).get("name") == "t2-tracking-ii"
    defined = {
        u.get("name"): {k: v for k, v in u.find("ssc:BaseUnit", NS).attrib.items()}
        for u in root.iterfind("ssd:Units/ssc:Unit", NS)
    }
    seen = set()
    for comp in system.iterfind("ssd:Elements/ssd:Component", NS):
        md = read_model_description(str(FMU_DIR / "fmi2" / Path(comp.get("source")).name))
        fmu_units = {v.name: v.unit for v in md.modelVariables}
        base = {u.name: u.baseUnit for u in md.unitDefinitions}
        for con in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
            typed = con[0]
            if typed.tag != f"{{{ssp_format.SSC}}}Real":
                continue
            assert typed.get("unit") == fmu_units[con.get("name")], (comp.get("name"), con.get("name"))
            if typed.get("unit"):
                b = base[typed.get("unit")]
                expected = {
                    e: str(getattr(b, e)) for e in ("kg", "m", "s", "A", "K", "mol", "cd", "rad") if getattr(b, e)
                }
                assert defined[typed.get("unit")] == expected
                seen.add(typed.get("unit"))
    assert seen == set(defined) and {"rad", "rad/s", "N.m", "N.m.s/rad"} <= seen


def test_export_refuses_a_unit_mismatch_and_carries_a_deliberate_one(tmp_path):
    s = short(T1)
    c = next(c for c in s.connections if c.target == ("observer", "y"))
    c.source = ("plant", "x2")
    with pytest.raises(UserError, match=r"plant\.x2 \(rad/s\) -> observer\.y \(rad\): the units differ") as refused:
        ssp_export.export(s, tmp_path / "x.ssp")
    assert "\n" not in str(refused.value)
    c.units = "ignore"
    archive = ssp_export.export(s, tmp_path / "ignored.ssp")
    root = etree.fromstring(zipfile.ZipFile(archive).read("SystemStructure.ssd"))
    y = root.find(".//ssd:Component[@name='observer']/ssd:Connectors/ssd:Connector[@name='y']/ssc:Real", NS)
    assert y.get("unit") is None  # tools that check connector units (OMSimulator) check none here
    connection = root.find(".//ssd:Connection[@endElement='observer'][@endConnector='y']", NS)
    assert connection.find(".//frictwin:Connection", NS).get("units") == "ignore"
    assert ssp_format.validate(etree.tostring(root), "1.0") == []
    back = ssp_import.load(archive)
    assert next(c for c in back.connections if c.target == ("observer", "y")).units == "ignore"
    a, b = simulate(s), simulate(back)
    assert a.result.completed and np.array_equal(a.all, b.all)


def test_export_ssp_no_unit_check_exports_only_the_mismatched_connection_as_ignored(tmp_path):
    """The command line refuses the mismatch in one line naming both ends; --no-unit-check exports
    that connection (and no other) as units = "ignore", and the archive runs without the option."""
    toml = tmp_path / "mismatch.toml"
    toml.write_text(T1.read_text().replace('"sensor.y -> observer.y"', '"plant.x2 -> observer.y"'))
    cli = [sys.executable, "-m", "orchestrator"]
    refused = subprocess.run(
        cli + ["export-ssp", toml, "-o", tmp_path / "x.ssp", "--stop-time", "0.5"], capture_output=True, text=True
    )
    lines = refused.stderr.strip().splitlines()
    assert refused.returncode == 2 and len(lines) == 1
    assert "plant.x2 (rad/s) -> observer.y (rad): the units differ" in lines[0] and "--no-unit-check" in lines[0]
    out = tmp_path / "ignored.ssp"
    done = subprocess.run(
        cli + ["export-ssp", toml, "-o", out, "--stop-time", "0.5", "--no-unit-check"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    root = etree.fromstring(zipfile.ZipFile(out).read("SystemStructure.ssd"))
    ignored = {
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in root.iterfind(".//ssd:Connection", NS)
        if c.find(".//frictwin:Connection", NS) is not None
    }
    assert ignored == {("plant", "x2", "observer", "y")}
    connector = ".//ssd:Component[@name='{}']/ssd:Connectors/ssd:Connector[@name='{}']/ssc:Real"
    assert root.find(connector.format("observer", "y"), NS).get("unit") is None
    assert root.find(connector.format("plant", "u"), NS).get("unit") == "N.m"
    ran = subprocess.run(cli + ["run", out, "-o", tmp_path / "ignored.mcap"], capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr


def test_export_fmu_refuses_a_unit_mismatch_as_the_run_does(tmp_path):
    from orchestrator.interop.container import export_fmu

    s = short(T1)
    c = next(c for c in s.connections if c.target == ("observer", "y"))
    c.source = ("plant", "x2")
    with pytest.raises(UserError, match=r"plant\.x2 \(rad/s\) -> observer\.y \(rad\): the units differ") as refused:
        export_fmu(s, tmp_path / "x.fmu")
    assert "\n" not in str(refused.value) and not (tmp_path / "x.fmu").exists()
    s.check_units = False  # export-fmu --no-unit-check
    assert export_fmu(s, tmp_path / "x.fmu").is_file()


def test_import_refuses_a_connector_unit_that_is_not_its_variables(tmp_path):
    archive = ssp_export.export(short(T1), tmp_path / "t1.ssp")
    with zipfile.ZipFile(archive) as z:
        members = {n: z.read(n) for n in z.namelist()}
    ssd = members["SystemStructure.ssd"].decode()
    head, sep, tail = ssd.partition('<ssd:Component name="observer"')
    members["SystemStructure.ssd"] = (
        head + sep + tail.replace('<ssc:Real unit="rad"/>', '<ssc:Real unit="rad/s"/>', 1)
    ).encode()
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(bad, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    with pytest.raises(UserError) as refused:
        ssp_import.load(bad)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(str(bad))
    assert (
        "component 'observer': connector 'y' declares the unit 'rad/s', but IIObserverPendulum.fmu's variable"
        in message
    )


def test_an_ssp_runs_metadata_names_fmus_that_outlive_the_run(tmp_path):
    """<instance>.path in the log of an SSP run names the FMU the run loaded: in the FMU cache, not
    in a temporary folder removed when the run ends (the system temp dir is a folder of its own here)."""
    import os

    from orchestrator.logs.reader import read_log

    archive = ssp_export.export(short(T1, seconds=0.01), tmp_path / "t1.ssp")
    cache, temp = tmp_path / "cache", tmp_path / "tmp"
    temp.mkdir()
    env = {**os.environ, "FRICTWIN_CACHE": str(cache), "TMPDIR": str(temp)}
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", archive, "-o", tmp_path / "t1.mcap"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    run_meta = read_log(tmp_path / "t1.mcap").run
    paths = [Path(run_meta[f"{i}.path"]) for i in ("source", "plant", "sensor", "observer")]
    for path in paths:
        assert path.is_file() and path.is_relative_to(cache), path
    assert len({p.name for p in paths}) == 4 and list(temp.iterdir()) == []
