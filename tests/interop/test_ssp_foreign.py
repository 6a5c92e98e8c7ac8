"""SSPs of other tools: free-text component names, .ssd files and folders, SSV values with their
types and units, nested systems, and the one-line refusals; third-party systems (the OSP dp-ship
demo, libcosim's crane and SSP 2.0 test data, OMSimulator's testsuite) against analytic values,
the FMUs' own start values and, slow, Ecos and libcosim on the same SSP."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from orchestrator import export_ssp, load_scenario, read_log, run_scenario
from orchestrator.errors import UserError
from orchestrator.interop import engines
from orchestrator.interop.ssp_import import instance_names
from orchestrator.paths import FMU_DIR, ROOT

CORPUS = ROOT.parent / "shared" / "third-party-fmus"
REFERENCE = ROOT.parent / "shared" / "reference-fmus"
DP_SHIP = CORPUS / "open-simulation-platform+demo-cases" / "dp-ship"
LIBCOSIM = CORPUS / "open-simulation-platform+libcosim" / "tests" / "data"
OMS = CORPUS / "OpenModelica+OMSimulator" / "testsuite" / "tests" / "resources"
FRICTWIN = [sys.executable, "-m", "orchestrator"]


def third_party(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is not there (the third-party corpus lives in ../shared/third-party-fmus)")
    return path


def third_party_system(folder: Path) -> Path:
    """A system folder of the corpus, skipped unless its SystemStructure.ssd and every file that
    names (FMUs, .ssv, nested .ssd) are all there: a corpus being gathered may hold only some."""
    ssd = third_party(folder / "SystemStructure.ssd")
    for source in etree.parse(str(ssd)).xpath("//@source"):
        third_party(folder / source)
    return folder


def frictwin(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*FRICTWIN, *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def refused(*args) -> str:
    """The one line a refused run prints (exit 2)."""
    proc = frictwin(*args)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, (args, proc.returncode, proc.stderr)
    return lines[0]


def refusal(path: Path) -> str:
    """The message load_scenario refuses ``path`` with (what the CLI prints after 'error: ')."""
    with pytest.raises(UserError) as exc:
        load_scenario(path)
    return str(exc.value)


def simulate(path: Path, out: Path, **overrides):
    result = run_scenario(path, out, **overrides)
    assert result.completed, result.message
    return read_log(out)


NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="{ssd}" xmlns:ssc="{ssc}" xmlns:ssv="{ssv}" name="named" version="1.0">
  <ssd:System name="named">
    <ssd:Elements>
      <ssd:Component name="Signal Source" source="fmus/SignalSource.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding source="values/source.ssv"/></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="Signal_Source" source="fmus/Sensor.fmu"/>
      <ssd:Component name="2nd sensor" source="fmus/Sensor.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="inline"><ssv:Parameters>
            <ssv:Parameter name="quantum"><ssv:Real value="0.5"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="Signal Source" startConnector="u" endElement="Signal_Source" endConnector="x"/>
      <ssd:Connection startElement="Signal Source" startConnector="u" endElement="2nd sensor" endConnector="x">
        <ssc:LinearTransformation factor="2" offset="1"/>
      </ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="0.5"/>
</ssd:SystemStructureDescription>
""".format(**NS)
SOURCE_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="{ssv}" xmlns:ssc="{ssc}" version="1.0" name="source">
  <ssv:Parameters>
    <ssv:Parameter name="kind"><ssv:Integer value="0"/></ssv:Parameter>
    <ssv:Parameter name="A"><ssv:Real value="3"/></ssv:Parameter>
    <ssv:Parameter name="omega"><ssv:Real value="{omega}" unit="{unit}"/></ssv:Parameter>
  </ssv:Parameters>
  <ssv:Units>
    <ssc:Unit name="deg/s"><ssc:BaseUnit rad="1" s="-1" factor="0.017453292519943295"/></ssc:Unit>
    <ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>
  </ssv:Units>
</ssv:ParameterSet>
"""


def named_system(folder: Path, ssd: str = SSD, omega: str = "286.4788975654116", unit: str = "deg/s") -> Path:
    """A folder with an SSD naming its components in free text, its FMUs in fmus/, an .ssv in
    values/ giving omega in deg/s (286.478... deg/s = 5 rad/s)."""
    (folder / "fmus").mkdir(parents=True)
    (folder / "values").mkdir()
    for model in ("SignalSource", "Sensor"):
        shutil.copy(FMU_DIR / "fmi2" / f"{model}.fmu", folder / "fmus")
    (folder / "SystemStructure.ssd").write_text(ssd)
    (folder / "values" / "source.ssv").write_text(SOURCE_SSV.format(omega=omega, unit=unit, **NS))
    return folder


def zipped(folder: Path, out: Path) -> Path:
    with zipfile.ZipFile(out, "w") as z:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(folder).as_posix())
    return out


def test_instance_names_keep_identifiers_and_map_free_text_deterministically():
    names = [
        "DP Controller",
        "Observer",
        "DP_Controller",
        "Thrust  Allocation",
        "2nd sensor",
        "SuT.motor",
        "x-1",
        "x_1",
        "",
        "Wärme tauscher",
    ]
    assert instance_names(names) == {
        "DP Controller": "DP_Controller_2",  # DP_Controller is an identifier and keeps its name
        "Observer": "Observer",
        "DP_Controller": "DP_Controller",
        "Thrust  Allocation": "Thrust_Allocation",
        "2nd sensor": "_2nd_sensor",
        "SuT.motor": "SuT_motor",
        "x-1": "x_1_2",
        "x_1": "x_1",
        "": "component",
        "Wärme tauscher": "Wärme_tauscher",
    }
    assert instance_names(["a b", "a b c"]) == {"a b": "a_b", "a b c": "a_b_c"}


def test_free_text_names_run_set_log_and_export_back(tmp_path):
    """The instance names serve --set, connections and topics; the SSP names stay in the
    metadata, the attached scenario and the export."""
    folder = named_system(tmp_path / "named")
    out = tmp_path / "named.mcap"
    proc = frictwin("run", folder, "-o", out, "--set", "Signal_Source_2.A=4")
    assert proc.returncode == 0, proc.stderr
    log = read_log(out)
    assert set(log.topics) == {"/Signal_Source_2", "/Signal_Source", "/_2nd_sensor"}
    assert log.run["Signal_Source_2.ssp_name"] == "Signal Source" and "Signal_Source.ssp_name" not in log.run
    assert log.run["_2nd_sensor.ssp_name"] == "2nd sensor"
    t, u = log.signal("Signal_Source_2.u")
    assert np.allclose(u, 4 * np.sin(5 * t / 1e9), rtol=0, atol=1e-12)  # A from --set, omega 5 rad/s
    assert np.array_equal(log.signal("Signal_Source.y")[1], u)
    assert np.array_equal(log.signal("_2nd_sensor.y")[1], np.round((2 * u + 1) / 0.5) * 0.5)
    attached = tomllib.loads(log.attachments[0].data.decode())
    assert attached["instances"]["Signal_Source_2"]["ssp_name"] == "Signal Source"
    archive = export_ssp(load_scenario(folder), tmp_path / "back.ssp")
    root = etree.fromstring(zipfile.ZipFile(archive).read("SystemStructure.ssd"))
    # the export names components by identifiers (OMSimulator refuses others), the SSP's names described
    assert [(c.get("name"), c.get("description")) for c in root.iterfind(".//ssd:Component", NS)] == [
        ("Signal_Source_2", "Signal Source"),
        ("Signal_Source", None),
        ("n_2nd_sensor", "2nd sensor"),
    ]
    assert {(c.get("startElement"), c.get("endElement")) for c in root.iterfind(".//ssd:Connection", NS)} == {
        ("Signal_Source_2", "Signal_Source"),
        ("Signal_Source_2", "n_2nd_sensor"),
    }
    back = load_scenario(archive)
    assert {n: i.ssp_name for n, i in back.instances.items()} == {
        "Signal_Source_2": None,
        "Signal_Source": None,
        "n_2nd_sensor": None,
    }
    assert back.instances["Signal_Source_2"].parameters["omega"] == pytest.approx(5.0, rel=1e-15)


def test_an_ssd_file_its_folder_and_the_zipped_folder_run_alike(tmp_path):
    folder = named_system(tmp_path / "named")
    forms = {"folder": folder, "ssd": folder / "SystemStructure.ssd", "ssp": zipped(folder, tmp_path / "named.ssp")}
    logs = {}
    for form, path in forms.items():
        proc = frictwin("run", path, "-o", tmp_path / f"{form}.mcap", "--stop-time", "0.1")
        assert proc.returncode == 0, (form, proc.stderr)
        logs[form] = read_log(tmp_path / f"{form}.mcap")
    for form in ("ssd", "ssp"):
        assert logs[form].topics.keys() == logs["folder"].topics.keys()
        for topic, data in logs["folder"].topics.items():
            for name, values in data.fields.items():
                assert np.array_equal(logs[form].topics[topic].fields[name], values), (form, topic, name)
    assert len(logs["ssp"].topic("Signal_Source_2").times_ns) == 101


def test_ssv_reals_are_converted_into_their_variables_units(tmp_path):
    """omega in deg/s reaches the FMU in rad/s; units of another dimension, or without a
    definition, are refused naming the .ssv file and the parameter."""
    s = load_scenario(named_system(tmp_path / "deg", omega="90"))
    assert s.instances["Signal_Source_2"].parameters["omega"] == 90 * math.pi / 180
    s = load_scenario(named_system(tmp_path / "rad", omega="2.5", unit="rad/s"))
    assert s.instances["Signal_Source_2"].parameters["omega"] == 2.5
    line = refusal(named_system(tmp_path / "mm", unit="mm"))
    assert line.startswith(
        f"{tmp_path / 'mm'}: values/source.ssv: parameter omega: unit 'mm' does not convert to "
        f"the variable's 'rad/s' (different dimensions)"
    ), line
    line = refused("run", named_system(tmp_path / "fur", unit="furlong/s"), "-o", tmp_path / "x.mcap")
    assert (
        "parameter omega: unit 'furlong/s' differs from the variable's 'rad/s' and 'furlong/s' has no "
        "definition" in line
    )


def test_sources_and_bindings_that_leave_the_folder_or_name_nothing_are_one_line_errors(tmp_path):
    def case(name: str, old: str, new: str) -> Path:
        return named_system(tmp_path / name, ssd=SSD.replace(old, new, 1))

    fmu = 'source="fmus/SignalSource.fmu"'
    evil = zipped(named_system(tmp_path / "evil"), tmp_path / "evil.ssp")
    with zipfile.ZipFile(evil, "a") as z:
        z.writestr("../SystemStructure.ssd", SSD)
    cases = [
        (case("up", fmu, 'source="../SignalSource.fmu"'), "source '../SignalSource.fmu' climbs out with '..'"),
        (case("abs", fmu, f'source="{FMU_DIR}/fmi2/SignalSource.fmu"'), "is absolute (a path or a URI)"),
        (case("uri", fmu, 'source="file:///tmp/SignalSource.fmu"'), "is absolute (a path or a URI)"),
        (case("bs", fmu, 'source="fmus\\SignalSource.fmu"'), "holds a backslash"),
        (
            case("ssv", '"values/source.ssv"', '"values/../../x.ssv"'),
            "Component 'Signal Source' ParameterBinding 1: source 'values/../../x.ssv' climbs out",
        ),
        (case("gone", fmu, 'source="fmus/Other.fmu"'), "its FMU 'fmus/Other.fmu' is not in the folder"),
        (
            case("var", '<ssv:Parameter name="quantum">', '<ssv:Parameter name="quantumm">'),
            "ParameterBinding 1: parameter quantumm: Sensor.fmu (component '2nd sensor') has no variable 'quantumm'",
        ),
        (
            case("elem", 'endElement="Signal_Source"', 'endElement="Signal Sink"'),
            "Connection 1 (Signal Source.u -> Signal Sink.x): 'Signal Sink' is no element of the system",
        ),
        (
            case("twice", 'endElement="2nd sensor" endConnector="x"', 'endElement="Signal_Source" endConnector="x"'),
            "Connection 2 (Signal Source.u -> Signal_Source.x): Signal_Source.x is already fed by",
        ),
        (
            case("ssp", 'source="fmus/Sensor.fmu"/>', 'source="fmus/Sensor.fmu" type="application/x-ssp-package"/>'),
            "Component 'Signal_Source': nested SSP archives are not supported",
        ),
        (
            case("sig", "<ssd:Elements>", '<ssd:Elements><ssd:SignalDictionaryReference name="d" dictionary="x"/>'),
            "SignalDictionaryReference 'd': SignalDictionaryReference elements are not supported",
        ),
        (tmp_path, "a folder without SystemStructure.ssd"),
        (evil, "zip entry '../SystemStructure.ssd' climbs out of the archive with '..'; refused"),
        (tmp_path / "none.ssd", "none.ssd: no such SSD file"),
    ]
    for path, expected in cases:
        line = refusal(path)
        assert expected in line and line.startswith(str(path)), (expected, line)
    assert "source '../SignalSource.fmu' climbs out" in refused("run", cases[0][0], "-o", tmp_path / "x.mcap")
    # a real one: libcosim's test SSDs name their FMUs in a sibling folder
    demo = third_party(LIBCOSIM / "ssp" / "demo" / "SystemStructure.ssd")
    assert "source '../../fmi2/CraneController.fmu' climbs out with '..'" in refusal(demo)


def test_a_nested_system_file_and_bound_system_connectors_are_flattened(tmp_path):
    """A component whose source is another SSD, with a system connector bound to 7 that feeds the
    inner source's A through a factor 2, and an inner sensor fed through the nested system's
    connectors: one connection source.u -> sen.x with factor 3 * 0.5."""
    folder = tmp_path / "nested"
    (folder / "sub").mkdir(parents=True)
    for model in ("SignalSource", "Sensor"):
        shutil.copy(FMU_DIR / "fmi2" / f"{model}.fmu", folder / "sub")
    head = (
        '<?xml version="1.0"?><ssd:SystemStructureDescription xmlns:ssd="{ssd}" xmlns:ssc="{ssc}" '
        'xmlns:ssv="{ssv}" name="{name}" version="1.0">'
    )
    (folder / "sub" / "inner.ssd").write_text(
        (
            head
            + """<ssd:System name="inner">
      <ssd:Connectors><ssd:Connector name="level" kind="parameter"/><ssd:Connector name="out" kind="output"/>
        <ssd:Connector name="back" kind="input"/></ssd:Connectors>
      <ssd:Elements><ssd:Component name="source one" source="SignalSource.fmu"/>
        <ssd:Component name="sen" source="Sensor.fmu"/></ssd:Elements>
      <ssd:Connections>
        <ssd:Connection startConnector="level" endElement="source one" endConnector="A">
          <ssc:LinearTransformation factor="2"/></ssd:Connection>
        <ssd:Connection startElement="source one" startConnector="u" endConnector="out">
          <ssc:LinearTransformation factor="3"/></ssd:Connection>
        <ssd:Connection startConnector="back" endElement="sen" endConnector="x"/>
      </ssd:Connections></ssd:System></ssd:SystemStructureDescription>"""
        ).format(name="inner", **NS)
    )
    (folder / "SystemStructure.ssd").write_text(
        (
            head
            + """<ssd:System name="outer">
      <ssd:Elements><ssd:Component name="Sub" type="application/x-ssp-definition" source="sub/inner.ssd">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>
            <ssv:Parameter name="level"><ssv:Real value="7"/></ssv:Parameter>
            <ssv:Parameter name="source one.kind"><ssv:Integer value="2"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component></ssd:Elements>
      <ssd:Connections><ssd:Connection startElement="Sub" startConnector="out" endElement="Sub" endConnector="back">
        <ssc:LinearTransformation factor="0.5"/></ssd:Connection></ssd:Connections>
      </ssd:System><ssd:DefaultExperiment stopTime="0.01"/></ssd:SystemStructureDescription>"""
        ).format(name="outer", **NS)
    )
    s = load_scenario(folder)
    assert {n: i.ssp_name for n, i in s.instances.items()} == {"Sub_source_one": "Sub.source one", "Sub_sen": "Sub.sen"}
    assert s.instances["Sub_source_one"].parameters == {"A": 14.0, "kind": 2}
    [c] = s.connections
    assert (str(c), c.factor, c.offset) == ("Sub_source_one.u -> Sub_sen.x", 1.5, 0.0)
    assert np.all(simulate(folder, tmp_path / "n.mcap").signal("Sub_sen.y")[1] == 21.0)  # 1.5 * 14, constant


def test_libcosims_ssp2_scalars_reach_every_type_of_the_reference_feedthrough(tmp_path):
    """libcosim's SSP 2.0 test set (Float32/64, every Int/UInt width at its limits, Boolean "1",
    a String with spaces, Binary, an Enumeration item name) bound to the Reference FMUs'
    Feedthrough, whose outputs copy its inputs; the SSD's other component (an FMU not at hand)
    is left out, its source pointed into the folder."""
    ssd = third_party(LIBCOSIM / "ssp" / "SSP20" / "SystemStructure.ssd")
    fmu = third_party(REFERENCE / "fmi3" / "Feedthrough.fmu")
    root = etree.parse(str(ssd)).getroot()
    for c in root.iter(f"{{{NS['ssd']}}}Component"):
        if c.get("name") == "arrays":
            c.getparent().remove(c)
        c.set("source", "Feedthrough.fmu")
    (tmp_path / "SystemStructure.ssd").write_bytes(etree.tostring(root))
    shutil.copy(ssd.parent / "scalars.ssv", tmp_path)
    shutil.copy(fmu, tmp_path)
    log = simulate(tmp_path / "SystemStructure.ssd", tmp_path / "s.mcap", stop_time=0.01)
    last = {k: v[-1] for k, v in log.topic("feedthrough").fields.items()}
    assert last["Float64_continuous_output"] == 1.25 and last["Float32_continuous_output"] == -2.5
    assert [
        int(last[f"{t}_output"]) for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")
    ] == [-128, 255, -32768, 65535, -(2**31), 2**32 - 1, -(2**63), 2**64 - 1]
    assert last["Boolean_output"] and last["String_output"] == "  exact text  "
    assert last["Binary_output"] == bytes.fromhex("000afeff") and last["Enumeration_output"] == 2  # "Option 2"


def test_omsimulators_dc_motor_reaches_its_analytic_steady_state(tmp_path):
    """OMSimulator's dcmotor SSD (easySSP): nested system SuT, system connectors on two levels,
    Dymola 2024x Model Exchange FMUs, SSV values with units. The motor (U = 12 V, R = 0.5 Ohm,
    k = 0.1 N.m/A, d = 0.001 N.m.s/rad, load -0.5 N.m) settles at w = (kU/R - 0.5)/(k^2/R + d),
    I = (U - k w)/R; its time constant J/(k^2/R + d) = 0.095 s is 1/30 of the run."""
    folder = third_party_system(OMS / "dcmotor")
    log = simulate(folder, tmp_path / "m.mcap", stop_time=3.0)
    assert log.run["SuT_edrive_mass.ssp_name"] == "SuT.edrive_mass"
    assert log.run["SuT_edrive_mass.interface"] == "model-exchange"
    w, current = (12 * 0.1 / 0.5 - 0.5) / (0.1**2 / 0.5 + 0.001), None
    current = (12 - 0.1 * w) / 0.5
    assert log.signal("SuT_edrive_mass.wB")[1][-1] == pytest.approx(w, rel=1e-6)
    assert log.signal("SuT_emachine_model.I")[1][-1] == pytest.approx(current, rel=1e-6)
    assert log.signal("stimuli_model.U")[1][-1] == 12.0


def test_omsimulators_parameters_through_system_connectors(tmp_path):
    """import_export_parameters1: the system's .ssv binds its connectors k_cref = 30 and
    Input_cref = -20, which its connections feed to addP.k1 and addP.u1 (overriding the .ssv's
    addP.k1 = 10): y = k1 u1 + k2 u2 = 30 * -20. toplevelparameter1: the system's addP.k1 = -200
    overrides the component's own .ssv (k1 = 10)."""
    log = simulate(third_party_system(OMS / "import_export_parameters1"), tmp_path / "p.mcap", stop_time=0.01)
    assert np.all(log.signal("addP.y")[1] == -600.0)
    assert tomllib.loads(log.attachments[0].data.decode())["instances"]["addP"]["parameters"] == {
        "k2": -1.0,
        "k1": 30.0,
        "u1": -20.0,
    }
    s = load_scenario(third_party_system(OMS / "toplevelparameter1"))
    assert s.instances["addP"].parameters == {"k1": -200.0, "k2": -300.0}


def test_libcosims_crane_runs_with_its_binding_and_the_osp_jacobi_coupling(tmp_path):
    """The 20-sim crane of libcosim's demo.ssp couples efforts and flows both ways (a feedthrough
    cycle, which the OSP's Jacobi algorithm runs); its binding mt0_init = 69 (the FMU's start
    value is 0) reaches the output Act_Limits[1] (which then moves by 3e-10 in 10 ms)."""
    archive = third_party(LIBCOSIM / "ssp" / "demo" / "demo.ssp")
    s = load_scenario(archive)
    assert s.coupling == "jacobi" and s.step_ns == 100_000 and s.stop_ns == 200_000
    assert s.instances["KnuckleBoomCrane"].parameters == {"Spring_Joint.k": 0.005, "mt0_init": 69.0}
    for sets, expected in (([], 69.0), (["KnuckleBoomCrane.mt0_init=50"], 50.0)):
        log = simulate(archive, tmp_path / "c.mcap", stop_time=0.01, sets=sets)
        limit = log.signal("KnuckleBoomCrane.Act_Limits[1]")[1]
        assert limit[0] == expected and np.allclose(limit, expected, rtol=1e-9, atol=0)
    # ordered coupling solves its loop (Act_Limits, p_Crane.f) by iteration: the same binding comes through
    log = simulate(archive, tmp_path / "o.mcap", stop_time=0.01, coupling="ordered")
    assert int(log.result["loop_points"]) > 0
    limit = log.signal("KnuckleBoomCrane.Act_Limits[1]")[1]
    assert limit[0] == 69.0 and np.allclose(limit, 69.0, rtol=1e-9, atol=0)


# -- the OSP dp-ship demo ------------------------------------------------------------------

DP_NAMES = {
    "DP_Controller": "DP Controller",
    "Observer": None,
    "Reference_Generator": "Reference Generator",
    "Thrust_Allocation": "Thrust Allocation",
    "Ship": None,
}


def test_the_dp_ship_demo_runs_from_its_folder_and_zipped_alike(tmp_path):
    """Five FMI 1.0 FMUs (20-sim and others; DPController.fmu fails the FMI schema, so it runs
    with validate = false), component names with spaces, step 0.04 s from the OSP annotation."""
    third_party_system(DP_SHIP)
    archive = zipped(DP_SHIP, tmp_path / "dp-ship.ssp")
    logs = []
    for path in (DP_SHIP, archive):
        out = tmp_path / f"{path.name}.mcap"
        proc = frictwin("run", path, "-o", out, "--stop-time", "2")
        assert proc.returncode == 0, proc.stderr
        logs.append(read_log(out))
    folder, zipped_log = logs
    assert {name: folder.run.get(f"{name}.ssp_name") for name in DP_NAMES} == DP_NAMES
    assert folder.run["coupling"] == "jacobi" and folder.run["step_ns"] == "40000000"
    assert "validate = false" in folder.run["DP_Controller.validation"]
    assert len(folder.topic("Ship").times_ns) == 51
    for topic, data in folder.topics.items():
        for name, values in data.fields.items():
            assert np.array_equal(zipped_log.topics[topic].fields[name], values), (topic, name)
    assert np.max(np.abs(folder.signal("Ship.q[1]")[1])) > 0  # the ship moves (waves and current)


@pytest.mark.slow
@pytest.mark.engines
def test_the_dp_ship_demo_matches_ecos_and_libcosim(tmp_path, record_property):
    """All three couple by Jacobi at the same 0.04 s points and, for these FMI 1.0 FMUs, read the
    same values before and after the transfer; they differ in the times they pass to doStep:
    we pass t_k = k h from integer ns and h, libcosim h = t_(k+1) - t_k in doubles, Ecos
    accumulates t += h. The thrust allocation (its QP once a second) and the controller amplify
    those last bits to at most 1.1e-10 of a signal's range (measured), hence 1e-9. At step 225
    Ecos' time is 8.999999999999984, below 9 s, so the once-a-second action comes a step later
    than at 9 s and the runs part (the controller's outputs by 90 %): up to 9 s we compare with
    Ecos, over the whole 10 s with libcosim, whose integer-ns points hit 9 s."""
    for engine in ("ecos", "libcosim"):
        reason = engines.missing(engine)
        if reason:
            pytest.skip(reason)
    third_party_system(DP_SHIP)
    archive = zipped(DP_SHIP, tmp_path / "dp-ship.ssp")
    proc = frictwin("run", archive, "-o", tmp_path / "ours.mcap", "--stop-time", "10")
    assert proc.returncode == 0, proc.stderr
    ours = read_log(tmp_path / "ours.mcap")
    record_property("frictwin_wall_s", ours.metadata["frictwin.result"]["wall_seconds"])
    t = 0.0
    for _ in range(225):
        t += 0.04
    assert t < 9.0  # Ecos' time at the step that ends at 9 s
    for engine, until, path in (("ecos", 8.96, DP_SHIP), ("libcosim", 10.0, archive)):
        results = engines.run(engine, path, 10.0)
        assert results.status == "completed", results.message
        record_property(f"{engine}_wall_s", results.metadata.get("wall_seconds"))
        theirs = read_log(engines.to_log(results, tmp_path / f"{engine}.mcap", path))
        worst = {}
        for topic, data in theirs.topics.items():
            for name, values in data.fields.items():
                tb, ta = data.times_ns, ours.topics[topic].times_ns
                assert np.array_equal(ta, tb)
                keep = tb <= round(until * 1e9)
                a, b = ours.topics[topic].fields[name][keep], values[keep]
                scale = np.max(np.abs(b))
                worst[f"{topic[1:]}.{name}"] = float(np.max(np.abs(a - b)) / scale) if scale else 0.0
        for inst in DP_NAMES:
            record_property(f"{engine}_max_rel_{inst}", max(v for k, v in worst.items() if k.startswith(inst + ".")))
        assert len(worst) == 26 and max(worst.values()) <= 1e-9, {k: v for k, v in worst.items() if v > 1e-9}
        if engine == "ecos":  # after 9 s the time bases part the runs
            later = theirs.signal("DP_Controller.ControlMz")[1][-25:] - ours.signal("DP_Controller.ControlMz")[1][-25:]
            assert np.max(np.abs(later)) > 100


@pytest.mark.slow
@pytest.mark.engines
def test_the_crane_is_no_farther_from_ecos_or_libcosim_than_they_are_from_each_other(tmp_path, record_property):
    """The 20-sim crane's internal integration amplifies the engines' last-bit time differences
    (see the dp-ship test) to 1e-7 of its forces within 1 s: Ecos and libcosim differ by up to
    3.2e-7 of a signal's range (measured). Our Jacobi run, sampled as each engine samples, is
    within that spread of both, signal by signal."""
    for engine in ("ecos", "libcosim"):
        reason = engines.missing(engine)
        if reason:
            pytest.skip(reason)
    archive = third_party(LIBCOSIM / "ssp" / "demo" / "demo.ssp")
    from orchestrator.cosim.run.master import run
    from orchestrator.cosim.run.scenario import apply_overrides
    from orchestrator.logs.recorder import McapRecorder

    logs, ours = {}, {}
    for engine in ("ecos", "libcosim"):
        results = engines.run(engine, archive, 1.0)
        assert results.status == "completed", results.message
        logs[engine] = read_log(engines.to_log(results, tmp_path / f"{engine}.mcap", archive))
        s = load_scenario(archive)
        apply_overrides(s, stop_time=1.0)
        assert run(s, [McapRecorder(tmp_path / f"ours-{engine}.mcap")], sample=engines.SAMPLE[engine]).completed
        ours[engine] = read_log(tmp_path / f"ours-{engine}.mcap")
    spread = {}
    for topic, data in logs["ecos"].topics.items():
        for name, values in data.fields.items():
            scale = np.max(np.abs(values))
            between = np.max(np.abs(values - logs["libcosim"].topics[topic].fields[name])) / scale
            for engine in ("ecos", "libcosim"):
                mine = ours[engine].topics[topic].fields[name]
                assert len(mine) == len(values) == 10_001
                diff = np.max(np.abs(mine - logs[engine].topics[topic].fields[name])) / scale
                assert diff <= max(between, 1e-15), (topic, name, engine, diff, between)
            spread[f"{topic[1:]}.{name}"] = float(between)
    record_property("ecos_vs_libcosim_max_rel", max(spread.values()))
    assert 1e-7 < max(spread.values()) < 1e-6
