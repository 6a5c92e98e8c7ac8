"""The instances of one FMU share its unpacked folder and so one loaded library, as the FMI
standard allows unless the FMU declares canBeInstantiatedOnlyOncePerProcess; such an FMU gets a
folder (a library) per instance, so it still runs twice in one process."""

from __future__ import annotations

import zipfile
from pathlib import Path

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run
from orchestrator.cosim.run.system import System
from orchestrator.paths import FMU_DIR
from tests.support.rows import Rows

SENSOR = FMU_DIR / "fmi2" / "Sensor.fmu"


def once_per_process(folder: Path) -> Path:
    """Our Sensor with canBeInstantiatedOnlyOncePerProcess="true" in its modelDescription."""
    out = folder / "OnceSensor.fmu"
    with zipfile.ZipFile(SENSOR) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                assert text.count("<CoSimulation") == 1
                data = text.replace(
                    "<CoSimulation", '<CoSimulation canBeInstantiatedOnlyOncePerProcess="true"'
                ).encode()
            dst.writestr(item, data)
    return out


def sensors(fmu: Path, n: int = 3) -> sc.Scenario:
    """A sine source feeding n instances of one Sensor FMU, each with its own noise-free gain."""
    instances = {"source": {"model": "SignalSource", "parameters": {"kind": 0, "A": 2.0, "omega": 3.0}}}
    connections = []
    for i in range(n):
        instances[f"s{i}"] = {"fmu": str(fmu)}
        connections.append(f"source.u -> s{i}.x")
    return sc.from_dict({"name": "sensors", "stop_time": 0.5, "instances": instances, "connections": connections})


def folders(s: sc.Scenario) -> dict[str, str]:
    system = System(s)
    try:
        return {name: slave.unzipdir for name, slave in system.slaves.items() if name != "source"}
    finally:
        system.close()


def test_instances_of_our_fmu_share_one_folder_and_library():
    found = folders(sensors(SENSOR))
    assert len(set(found.values())) == 1


def test_an_fmu_that_can_be_instantiated_once_per_process_gets_a_folder_each(tmp_path):
    found = folders(sensors(once_per_process(tmp_path)))
    assert len(set(found.values())) == 3
    assert sorted(Path(f).name.partition(".")[2] for f in found.values()) == ["", "2", "3"]


def test_instances_sharing_a_library_keep_their_own_state():
    """Three pendulums of one FMU file from three initial angles, in one system: each equals the
    same pendulum run alone, bit for bit (no state shared through the one library)."""
    pendulum = FMU_DIR / "fmi2" / "Pendulum.fmu"
    starts = (0.1, 0.5, -0.3)

    def system(names) -> sc.Scenario:
        instances = {n: {"fmu": str(pendulum), "parameters": {"x1_start": x}} for n, x in names}
        return sc.from_dict({"name": "pendulums", "stop_time": 1.0, "instances": instances})

    together = Rows()
    assert run(system([(f"p{i}", x) for i, x in enumerate(starts)]), [together]).completed
    assert len(set(folders(system([(f"p{i}", x) for i, x in enumerate(starts)])).values())) == 1
    for i, x in enumerate(starts):
        alone = Rows()
        assert run(system([(f"p{i}", x)]), [alone]).completed
        mine = dict(together.columns[f"p{i}"])["x1"]
        assert together.all[:, mine].tobytes() == alone.all[:, dict(alone.columns[f"p{i}"])["x1"]].tobytes()
        assert together.all[0, mine] == x
