"""Our FMUs as an FMI cross-check vendor tree for this platform (``frictwin export-cross-check``).

``fmus/<2.0|3.0>/<cs|me>/<platform>/frictwin/<version>/<Model>/`` holds the FMU, ``_in.csv``
(the paper's inputs, 1 s, held between 1 ms samples: the signals feeding the model in a shipped
scenario, our master's run), ``me`` for the continuous models without a sampled input,
``_ref.csv`` (our master's run of the FMU alone on them: Jacobi coupling, as the cross-check's
importers sample, the FMU's defaults), ``_ref.opt``, ReadMe.md and
LICENSE.txt, as the rules of the FMI cross-check repository ask (docs/interop.md).
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from components import all_components
from components.core.codegen import Generated, generate
from components.core.version import package_version
from orchestrator.errors import UserError
from orchestrator.paths import FMU_DIR, ROOT, SCENARIO_DIR

TOOL = "frictwin"
#: platform folder per FMI version (the cross-check repository's names for Linux x86-64)
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
STEP = 1e-3


#: the run's length: fmpy's cross-check simulates co-simulation FMUs at the default experiment's
#: step (1 ms), doubled until at most 1,000 steps cover the run, so 1 s keeps the reference's step
STOP_TIME = 1.0


@dataclass(frozen=True)
class Source:
    """Where a model's inputs come from: an instance of a shipped scenario."""

    scenario: str
    instance: str


SOURCES = {
    "Pendulum": Source("t1-sine-ii", "plant"),
    "StribeckPendulum": Source("t1-sine-ii", "plant"),
    "IIObserverPendulum": Source("t1-sine-ii", "observer"),
    "SMObserverPendulum": Source("t1-sine-sm-good-prior", "observer"),
    "Sensor": Source("t1-sine-ii", "sensor"),
    "SignalSource": Source("t1-sine-ii", "source"),
    "MultiSine": Source("t1-sine-ii", "source"),
    "HydroMechanical": Source("hydro-1-ii", "plant"),
    "IIObserverHydro": Source("hydro-1-ii", "observer"),
    "SMObserverHydro": Source("hydro-1-sm", "observer"),
    "AdaptiveTrackingController": Source("t2-tracking-ii", "controller"),
    "Reference": Source("t2-tracking-ii", "reference"),
}


def kinds(gen: Generated) -> tuple[str, ...]:
    """The interfaces a model is submitted with: Model Exchange for the continuous models whose
    inputs are not sampled measurements. Held between samples, the I&I observers' y makes their
    estimates jump at every sample (docs/interop.md), outside the rules' band of the values before."""
    return ("cs", "me") if gen.model_exchange and not gen.extrapolated else ("cs",)


def model_dir(tree: Path, fmi: int, kind: str, model: str) -> Path:
    """The folder of one FMU in the tree (``kind`` "cs" or "me")."""
    return tree / "fmus" / f"{fmi}.0" / kind / PLATFORM[fmi] / TOOL / package_version() / model


def _write_csv(path: Path, names: list[str], columns: list[np.ndarray]) -> None:
    header = ",".join(f'"{n}"' for n in names)
    rows = [",".join(repr(float(x)) for x in row) for row in zip(*columns, strict=True)]
    path.write_text("\n".join([header, *rows]) + "\n")


def _run(path: Path, log: Path, stop_time: float | None = None):
    """Our master's run of the scenario file into ``log``: the scenario and the log read back."""
    from orchestrator.cosim.run.master import run
    from orchestrator.cosim.run.scenario import apply_overrides, load
    from orchestrator.logs.reader import read_log
    from orchestrator.logs.recorder import McapRecorder

    scenario = load(path)
    apply_overrides(scenario, stop_time=stop_time)
    if not run(scenario, [McapRecorder(log)]).completed:
        raise UserError(f"{path}: the run for the cross-check did not complete")
    return scenario, read_log(log)


def _held(times: np.ndarray, columns: list[np.ndarray]) -> list[np.ndarray]:
    """Samples held until the next one, in the rules' form: a repeated time is a jump, its first
    row the value before it, its last the value after."""
    t = np.repeat(times, 2)[1:]
    return [t, *(np.repeat(c, 2)[:-1] for c in columns)]


def _paper_inputs(model: str, runs: dict, work: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times and the value of each input of the model, from our master's run of its scenario."""
    src = SOURCES[model]
    inputs = [v.name for v in all_components()[model].inputs]
    if src.scenario not in runs:
        runs[src.scenario] = _run(SCENARIO_DIR / f"{src.scenario}.toml", work / f"{src.scenario}.mcap", STOP_TIME)
    scenario, log = runs[src.scenario]
    feeding = {c.target[1]: c.source for c in scenario.connections if c.target[0] == src.instance}
    values = {name: log.topic(feeding[name][0])[feeding[name][1]] for name in inputs}
    return log.topic(src.instance).t, values


def _reference(model: str, fmi: int, kind: str, in_csv: Path | None, work: Path) -> tuple[np.ndarray, dict]:
    """Our master's run of the FMU alone on ``in_csv``: times and every output, 1 ms apart."""
    inputs = [v.name for v in all_components()[model].inputs]
    lines = [
        f'name = "cross-check-{model}"',
        f"stop_time = {STOP_TIME!r}",
        f"step = {STEP!r}",
        'coupling = "jacobi"',
        f"connections = [{', '.join(repr(f'in.{n} -> m.{n}').replace(chr(39), chr(34)) for n in inputs)}]",
        "[instances.m]",
        f'model = "{model}"',
        f"fmi_version = {fmi}",
        f'interface = "{"model-exchange" if kind == "me" else "co-simulation"}"',
    ]
    if in_csv is not None:
        lines += ["[instances.in]", f'table = "{in_csv.as_posix()}"']
    scenario = work / f"{model}-{fmi}-{kind}.toml"
    scenario.write_text("\n".join(lines) + "\n")
    topic = _run(scenario, scenario.with_suffix(".mcap"))[1].topic("m")
    return topic.t, {name: topic[name] for name in topic.fields}


README = """# {model} ({interface}, FMI {fmi}.0), exported by frictwin {version}

{description}.

* `{model}_in.csv`: the paper's inputs{inputs_from}, sampled every {step:g} s and held until
  the next sample (two rows per time: the value before and after), as the experiment applied them.
* `{model}_ref.csv`: frictwin's master running this FMU alone on `{model}_in.csv` with the
  FMU's default parameters, {step:g} s communication steps, Jacobi coupling (outputs read right
  after each step, as the cross-check importers read them){solver}; every {step:g} s.
* `{model}_ref.opt`: start, stop, step and relative tolerance of that run.

What an importer must do to reproduce frictwin's runs is in the FMU's documentation/index.html:
{notes}
Source and documentation: the frictwin repository (docs/fmus.md, docs/interop.md).
"""


def export(
    tree: Path, versions: tuple[int, ...] = (2, 3), models: list[str] | None = None, fmu_dir: Path = FMU_DIR
) -> list[Path]:
    """Write the vendor tree under ``tree`` (every model, or ``models``); returns the model folders written."""
    from components.core.fmu_build import fmu_path
    from components.core.model_description import importer_notes

    licence = (ROOT / "LICENSE").read_text()
    written = []
    runs: dict = {}
    with tempfile.TemporaryDirectory(prefix="frictwin-cross-check-") as tmp:
        work = Path(tmp)
        for model, component in all_components().items():
            if models is not None and model not in models:
                continue
            src = SOURCES[model]
            gen = generate(component)
            times, inputs = _paper_inputs(model, runs, work)
            in_csv = work / f"{model}_in.csv" if inputs else None
            if in_csv is not None:
                _write_csv(in_csv, ["time", *inputs], _held(times, list(inputs.values())))
            for fmi in versions:
                fmu = fmu_path(fmu_dir, model, fmi)
                if not fmu.exists():
                    raise UserError(f"{fmu}: no such FMU (run 'frictwin build' first)")
                for kind in kinds(gen):
                    folder = model_dir(tree, fmi, kind, model)
                    folder.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(fmu, folder / f"{model}.fmu")
                    if in_csv is not None:
                        shutil.copyfile(in_csv, folder / f"{model}_in.csv")
                    t, outputs = _reference(model, fmi, kind, in_csv, work)
                    names = [v.name for v in component.outputs]
                    _write_csv(
                        folder / f"{model}_ref.csv",
                        ["time", *names],
                        [t, *(outputs[n] for n in names)],
                    )
                    (folder / f"{model}_ref.opt").write_text(
                        f"StartTime, 0.0\nStopTime, {STOP_TIME!r}\nStepSize, {STEP!r}\nRelTol, 1e-10\n"
                    )
                    (folder / "ReadMe.md").write_text(
                        README.format(
                            model=model,
                            interface="Model Exchange" if kind == "me" else "Co-Simulation",
                            fmi=fmi,
                            version=package_version(),
                            description=component.description,
                            inputs_from=(
                                f" (`{'`, `'.join(inputs)}`, from frictwin's run of the scenario "
                                f"`{src.scenario}`, instance `{src.instance}`)"
                                if inputs
                                else " (none: the model has no inputs)"
                            ),
                            step=STEP,
                            solver=(
                                ", integrated by frictwin's CVODE (relative tolerance 1e-10) with inputs held "
                                "between steps"
                                if kind == "me"
                                else ""
                            ),
                            notes="\n".join(f"* {n}" for n in importer_notes(gen, kind)),
                        )
                    )
                    (folder / "LICENSE.txt").write_text(licence)
                    written.append(folder)
    return written
