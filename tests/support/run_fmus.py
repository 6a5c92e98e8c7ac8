"""Hostile FMUs for the run tests, built from a few lines of C: our Sensor (FMI 2.0 or 3.0) with
one line of its generated model.c changed so that, from t = ``TRIGGER`` s on, its step (the
discrete update inside doStep) hangs, dereferences NULL, aborts, calls exit(3) or recurses
until the stack overflows."""

from __future__ import annotations

import shutil
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from components.core.fmu_build import compile_binary
from orchestrator.paths import FMU_DIR

TRIGGER = 1.5  # simulated seconds: after the first flushed second
ACTIONS = {
    "hang": "for (;;) pause();",  # a C call that never returns (signals interrupt pause, not the loop)
    "segfault": "*(volatile int *)0 = 1;",
    "abort": "abort();",
    "exit": "exit(3);",
    "overflow": "volatile char big[65536]; big[0] = 1; update(v, t + big[100]); v[0] += big[1];",  # the stack
}
_UPDATE = "static void update(double *v, double t) {\n    (void)t;\n"


def build(kind: str, folder: Path, fmi: int = 2) -> Path:
    """``folder/<kind>-fmi<fmi>.fmu``: the Sensor that does ``ACTIONS[kind]`` from t = TRIGGER."""
    staged = folder / f"{kind}-fmi{fmi}"
    with zipfile.ZipFile(FMU_DIR / f"fmi{fmi}" / "Sensor.fmu") as zf:
        zf.extractall(staged)
    shutil.rmtree(staged / "binaries")
    model = staged / "sources" / "model.c"
    source = model.read_text()
    assert source.count(_UPDATE) == 1, "the generated model.c changed: adapt tests/support/run_fmus.py"
    source = "#include <signal.h>\n#include <stdlib.h>\n#include <unistd.h>\n" + source.replace(
        _UPDATE, f"{_UPDATE}    if (t >= {TRIGGER}) {{ {ACTIONS[kind]} }}\n"
    )
    model.write_text(source)
    compile_binary(staged, folder / f"{kind}-fmi{fmi}-build")
    fmu = folder / f"{kind}-fmi{fmi}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(staged.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(staged).as_posix())
    return fmu


def build_all(folder: Path, kinds=tuple(ACTIONS), versions=(2,)) -> dict[tuple[str, int], Path]:
    """Every hostile FMU, compiled in parallel: (kind, fmi) -> path."""
    jobs = [(k, v) for k in kinds for v in versions]
    with ThreadPoolExecutor(max_workers=2) as pool:
        paths = list(pool.map(lambda job: build(job[0], folder, job[1]), jobs))
    return dict(zip(jobs, paths, strict=True))


def session_fmus(tmp_path_factory) -> dict[tuple[str, int], Path]:
    """The hostile FMUs and the native guard, built once per session (the folder is reused by
    every module that asks)."""
    from orchestrator import native

    native.build()
    folder = tmp_path_factory.getbasetemp() / "hostile-fmus"
    done = folder / "done"
    if not done.exists():
        folder.mkdir(exist_ok=True)
        built = build_all(folder, versions=(2, 3))
        done.write_text("\n".join(f"{k} {v} {p.name}" for (k, v), p in built.items()))
    return {(line.split()[0], int(line.split()[1])): folder / line.split()[2] for line in done.read_text().splitlines()}


def scenario_with(fmu: Path, folder: Path, name: str = "s.toml", extra: str = "") -> Path:
    """T1 (sine, I&I observer) with its sensor replaced by ``fmu``."""
    from orchestrator.paths import SCENARIO_DIR

    text = (SCENARIO_DIR / "t1-sine-ii.toml").read_text().replace('model = "Sensor"', f'fmu = "{fmu}"')
    path = folder / name
    path.write_text(text + extra)
    return path
