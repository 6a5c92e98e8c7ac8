"""OMSimulator (OpenModelica's, v3.0 built from its sources): its command line (``run``) and its
Python API (``run_api``, in a child process) run an SSP archive; found at ``$OMSIMULATOR_HOME``,
else on the PATH, else in ``../tools/omsimulator``. Its fixed-step master steps every FMU, then
feeds the outputs through in the order of the direct feedthrough (our ``ordered``), time
accumulating t += h; its result file holds every variable as a double, twice per point (before and
after the feed-through): the last row of each time is the sample. The command line ignores the
SSD's stop time and tolerance (its defaults 1 s and 1e-4 apply); the Python API its step and
tolerance (it sets 1e-4 on the FMUs inside ``SSP.instantiate()``): the runners pass them from the
SSD's ``oms:FixedStepMaster``. A refusal gives OMSimulator's error lines.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from orchestrator.cosim.timebase import NS
from orchestrator.interop.ssp_import import SspSystem, read
from orchestrator.logs.importers import Results
from orchestrator.paths import ROOT

HOME = "OMSIMULATOR_HOME"  # the environment variable naming its installation (bin/, lib/)
TIMEOUT = 600  # seconds a run may take
API_SCRIPT = """
import sys
from OMSimulator import SSP
from OMSimulator.capi import Capi

ssp_path, temp, result, start, stop, step, tolerance = sys.argv[1:]
instantiate = Capi.instantiate


def with_tolerance(cref):  # the FMUs get their tolerance on instantiation, inside SSP.instantiate()
    Capi.setTolerance(cref + ".root", float(tolerance))
    return instantiate(cref)


Capi.instantiate = with_tolerance
model = SSP(ssp_path, temp_dir=temp).instantiate()
model.setResultFile(result)
model.setStartTime(float(start))
model.setStopTime(float(stop))
model.setFixedStepSize(float(step))
model.initialize()
model.simulate()
model.terminate()
model.delete()
"""


def home() -> Path:
    """Where OMSimulator is installed: ``$OMSIMULATOR_HOME``, else the prefix of the ``OMSimulator``
    on the PATH, else ``../tools/omsimulator`` beside the checkout."""
    if os.environ.get(HOME):
        return Path(os.environ[HOME])
    found = shutil.which("OMSimulator")
    return Path(found).resolve().parent.parent if found else ROOT.parent / "tools" / "omsimulator"


def _library() -> Path | None:
    """The folder holding the Python package ``OMSimulator`` and libOMSimulator.so."""
    return next((p.parent.parent for p in sorted(home().glob("lib/**/OMSimulator/__init__.py"))), None)


def missing(api: bool = False) -> str | None:
    """Why OMSimulator's command line (or Python API) cannot run here (None when it can)."""
    if not (home() / "bin" / "OMSimulator").is_file():
        return f"OMSimulator is not installed at {home()} (set {HOME}; docs/interop.md says how to build it)"
    if api and _library() is None:
        return f"OMSimulator's Python package is not under {home() / 'lib'}"
    return None


def _outcome(proc: subprocess.CompletedProcess, result: Path, system: SspSystem, meta: dict) -> Results:
    """The result file's values, or OMSimulator's error lines (and how it exited) when it wrote
    errors; its warnings (a schema check it failed, for one) in ``metadata["warnings"]``."""
    text = proc.stdout + proc.stderr
    errors = [" ".join(line.split()[1:]) for line in text.splitlines() if line.startswith("error:")]
    meta["warnings"] = "; ".join(
        " ".join(line.split()[1:]) for line in text.splitlines() if line.startswith("warning:")
    )
    if proc.returncode != 0 or not result.is_file() or errors:
        rc = proc.returncode
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit {rc}"
        return Results.failed(meta, f"{how}: {'; '.join(errors) or text.strip()[-500:]}")
    return read_result(result, system, meta)


def _settings(system: SspSystem, stop_time: float | None) -> tuple[float, float, float, float]:
    stop = system.stop_time if stop_time is None else stop_time
    return system.start_time, stop, system.step or 1e-3, system.tolerance or 1e-4


def run(ssp_path: Path, stop_time: float | None = None) -> Results:
    """The command line: ``OMSimulator ARCHIVE.ssp --startTime --stopTime --tolerance --resultFile``."""
    system = read(ssp_path)
    start, stop, _, tolerance = _settings(system, stop_time)
    meta = {"sampling": "after the feed-through (the last row of each time)", "interface": "command line"}
    if missing():
        return Results.failed(meta, missing())
    with tempfile.TemporaryDirectory(prefix="frictwin-oms-") as tmp:
        result = Path(tmp) / "result.mat"
        command = [
            str(home() / "bin" / "OMSimulator"),
            str(Path(ssp_path).resolve()),
            f"--startTime={start!r}",
            f"--stopTime={stop!r}",
            f"--tolerance={tolerance!r}",
            f"--resultFile={result}",
            f"--tempDir={tmp}",
            "--suppressPath=true",
        ]
        clock = time.perf_counter()
        proc = subprocess.run(command, cwd=tmp, capture_output=True, text=True, timeout=TIMEOUT)
        meta["wall_seconds"] = f"{time.perf_counter() - clock:.3f}"
        return _outcome(proc, result, system, meta)


def run_api(ssp_path: Path, stop_time: float | None = None) -> Results:
    """The Python API: ``SSP(archive).instantiate()``, the times, step and tolerance set, ``simulate()``."""
    system = read(ssp_path)
    settings = _settings(system, stop_time)
    meta = {"sampling": "after the feed-through (the last row of each time)", "interface": "Python API"}
    if missing(api=True):
        return Results.failed(meta, missing(api=True))
    library = str(_library())
    with tempfile.TemporaryDirectory(prefix="frictwin-oms-") as tmp:
        # TMPDIR: its SSP class makes a temporary folder of its own (tempfile.mkdtemp) and leaves it
        env = {**os.environ, "PYTHONPATH": library, "LD_LIBRARY_PATH": library, "TMPDIR": tmp}
        result = Path(tmp) / "result.mat"
        command = [sys.executable, "-c", API_SCRIPT, str(Path(ssp_path).resolve()), tmp, str(result)]
        clock = time.perf_counter()
        proc = subprocess.run(
            command + [repr(x) for x in settings], cwd=tmp, env=env, capture_output=True, text=True, timeout=TIMEOUT
        )
        meta["wall_seconds"] = f"{time.perf_counter() - clock:.3f}"
        return _outcome(proc, result, system, meta)


def _names(chars) -> list[str]:
    """The strings of a MAT v4 character matrix stored one per column (OpenModelica's result files)."""
    width = max(map(len, chars))
    grid = np.array([list(row.ljust(width)) for row in chars])
    return ["".join(grid[:, j]).rstrip() for j in range(grid.shape[1])]


def read_result(path: Path, system: SspSystem, meta: dict | None = None) -> Results:
    """Every output connector of the SSD from an OMSimulator result file (MAT v4, ``dataInfo``:
    matrix 1 constants, 2 series; a negative index negates), the last row of each time. Its time
    accumulates (t += h) to just short of the stop time, and one more, tiny step reaches it: of two
    times on one ns stamp the first is the communication point."""
    from scipy.io import loadmat

    mat = loadmat(str(path))
    names, info = _names(mat["name"]), mat["dataInfo"]
    series = mat["data_2"]
    rows = np.flatnonzero(np.r_[np.diff(series[0]) != 0, True])  # the last row of each time
    stamps = np.round(series[0][rows] * NS).astype(np.int64)
    last = rows[np.r_[True, np.diff(stamps) != 0]]
    stamps = np.round(series[0][last] * NS).astype(np.int64)
    values = {}
    for inst, outputs in system.outputs.items():
        for var in outputs:
            suffix = f".{system.names[inst]}.{var}"
            j = next((j for j, n in enumerate(names) if n.endswith(suffix)), None)
            if j is None:
                continue
            matrix, index = int(info[0, j]), int(info[1, j])
            column = np.sign(index) * (series if matrix in (0, 2) else mat["data_1"])[abs(index) - 1]
            values[f"{inst}.{var}"] = column[last] if matrix in (0, 2) else np.full(len(last), column[0])
    return Results(stamps, values, meta or {})
