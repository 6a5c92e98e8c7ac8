"""An FMU's functions as ``slaves.library`` binds them: fmpy's prototypes read once, each
instance's functions its own, bound on first use. The expectations are fmpy's own binding of the
same library (``FMU2Slave`` unchanged) and the symbols the library exports (ctypes)."""

from __future__ import annotations

import ctypes
import shutil

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from orchestrator.cosim.fmi import cache
from orchestrator.cosim.slaves import library
from orchestrator.errors import UserError
from orchestrator.paths import FMU_DIR

SENSOR = FMU_DIR / "fmi2" / "Sensor.fmu"


@pytest.fixture
def entries():
    """Unpacked folders of the Sensor FMU, one per instance (each its own copy of the library)."""
    held = []

    def entry() -> str:
        folder, release = cache.unpack(SENSOR)
        held.append(release)
        return str(folder)

    yield entry
    for release in held:
        release()


def options(folder: str, name: str) -> dict:
    md = read_model_description(str(SENSOR))
    return {"guid": md.guid, "unzipDirectory": folder, "modelIdentifier": "Sensor", "instanceName": name}


def test_functions_are_bound_on_first_use_with_fmpys_own_prototypes(entries):
    plain = FMU2Slave(**options(entries(), "plain"))  # fmpy's binding, every function at once
    folder = entries()
    ours = library.load(FMU2Slave, **options(folder, "ours"))
    symbols = ctypes.CDLL(f"{folder}/binaries/linux64/Sensor.so")  # the same library: the same handle
    assert len(ours._functions) == 0 and len(plain._functions) > 30
    for name, theirs in plain._functions.items():
        f = ours._functions[name]
        assert (f.argnames, f.argtypes, f.restype) == (*map(tuple, (theirs.argnames, theirs.argtypes)), theirs.restype)
        address = ctypes.cast(f, ctypes.c_void_p).value
        assert address == ctypes.cast(getattr(symbols, theirs.__name__), ctypes.c_void_p).value, name
        assert address != ctypes.cast(theirs, ctypes.c_void_p).value  # the other copy's library
    for fmu in (plain, ours):  # both run: instantiate, initialise, one step, free
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        fmu.terminate()
        fmu.freeInstance()


def test_two_instances_of_one_fmu_share_no_function_object(entries):
    a = library.load(FMU2Slave, **options(entries(), "a"))
    b = library.load(FMU2Slave, **options(entries(), "b"))
    assert a.dll._handle != b.dll._handle and a._functions is not b._functions
    fa, fb = a._functions["fmi2DoStep"], b._functions["fmi2DoStep"]
    assert fa is not fb and fa.argtypes == fb.argtypes
    fa.argtypes = ()  # changing one instance's function leaves the other's
    assert fb.argtypes == b._functions["fmi2DoStep"].argtypes != ()
    a.freeLibrary()
    b.freeLibrary()


def test_functions_the_library_lacks_are_refused_at_load_and_raise_when_called(entries, tmp_path):
    folder = entries()
    wrong = tmp_path / "binaries" / "x86_64-linux" / "Sensor.so"  # where FMU3Slave looks: an FMI 2.0 library
    wrong.parent.mkdir(parents=True)
    shutil.copy(f"{folder}/binaries/linux64/Sensor.so", wrong)
    exports = ctypes.CDLL(str(wrong))
    assert not hasattr(exports, "fmi3DoStep") and hasattr(exports, "fmi2DoStep")
    fmu = library.load(FMU3Slave, **options(str(tmp_path), "wrong"))
    with pytest.raises(library.MissingFunction, match="does not export fmi3DoStep"):
        fmu._functions["fmi3DoStep"](None, 0.0, 1e-3, True, None, None, None, None)
    element = read_model_description(str(SENSOR)).coSimulation
    with pytest.raises(UserError, match="^here: the FMU does not export fmi3InstantiateCoSimulation, which every"):
        library.check_functions(fmu, 3, "co-simulation", element, "here")
    library.check_functions(library.load(FMU2Slave, **options(folder, "right")), 2, "co-simulation", element, "here")
