"""A scenario's table instance as a co-simulation FMU, so other tools run the same system.

The binary is the same for every table: the C sources next to this module, compiled once per FMI
version as our component FMUs are (``compile_binary``), into ``fmus/.build/table/`` under the
fingerprint of the sources, flags and fmpy. Each table instance gets its own ``table-<name>.fmu``:
that binary, the sources, a modelDescription with one output per column and the data in
``resources/`` (``table.csv``, ``table.cfg``). FMI 3.0 keeps every numeric type; FMI 2.0 has
Real, 32-bit Integer and Boolean; String and Binary columns are refused, in one line.
"""

from __future__ import annotations

import atexit
import csv
import hashlib
import io
import shutil
import uuid
import zipfile
from pathlib import Path

import fmpy
import fmpy.build
from lxml import etree

from components.core.fmi import C_FLAGS
from components.core.version import package_version
from orchestrator.cosim.fmi.model_description import describe
from orchestrator.cosim.tables.table import Table, read_table
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.files import scratch, scratch_folder
from orchestrator.paths import FMU_DIR

MODEL_IDENTIFIER = "FrictwinTable"
#: no fused multiply-add: the FMU must round as numpy does in orchestrator/cosim/tables/table.py
SOURCE_DIR = Path(__file__).parent
HEADERS = ["ft_table.h"]
SOURCES = {2: ["ft_table.c", "ft_fmi2.c"], 3: ["ft_table.c", "ft_fmi3.c"]}
CACHE = FMU_DIR / ".build" / "table"
_FMI2 = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "Enumeration": "Enumeration"}
_INT32 = (-(2**31), 2**31 - 1)
_OUT: list[Path] = []


def _compile(directory: Path, build_dir: Path) -> None:
    """Compile the sources of an unzipped FMU into its binaries/ folder, as our component FMUs are."""
    from components.core.fmu_build import compile_binary  # sympy and the code generator: only to build

    try:
        compile_binary(directory, build_dir)
    except FileNotFoundError:
        raise RuntimeError("the table FMU needs cmake to build its runtime, and there is no cmake") from None


def _platform(fmi: int) -> str:
    return fmpy.platform if fmi == 2 else fmpy.platform_tuple


def _fingerprint(fmi: int) -> str:
    h = hashlib.sha256(f"{fmi}|{C_FLAGS}|{fmpy.__version__}|{fmpy.platform}".encode())
    for name in HEADERS + SOURCES[fmi]:
        h.update(name.encode())
        h.update((SOURCE_DIR / name).read_bytes())
    return h.hexdigest()[:16]


def binary(fmi: int) -> Path:
    """The compiled shared library for FMI ``fmi`` (built into the cache if it is not there)."""
    cached = CACHE / f"fmi{fmi}-{_fingerprint(fmi)}" / f"{MODEL_IDENTIFIER}.so"
    if cached.exists():
        return cached
    with scratch("table-build") as tmp:
        staged = tmp / "fmu"
        _stage(staged, fmi, _model_description(_probe(), fmi, "{0}", None))
        _compile(staged, tmp / "build")
        built = staged / "binaries" / _platform(fmi) / f"{MODEL_IDENTIFIER}.so"
        cached.parent.mkdir(parents=True, exist_ok=True)
        part = cached.with_name(f"{cached.name}.{uuid.uuid4().hex}.part")
        shutil.copyfile(built, part)
        part.replace(cached)  # atomic: a concurrent build writes the same bytes
    return cached


def _probe() -> Table:
    """A one-column table for the modelDescription the compiler step reads."""
    import numpy as np

    from orchestrator.cosim.tables.table import Column

    return Table(Path("probe.csv"), np.zeros(1, dtype=np.int64), {"y": Column("y", "Float64", np.zeros(1))}, "")


def _stage(directory: Path, fmi: int, model_description: bytes) -> None:
    """An unzipped source FMU: modelDescription, sources (and FMI 3's buildDescription)."""
    sources = directory / "sources"
    sources.mkdir(parents=True)
    (directory / "modelDescription.xml").write_bytes(model_description)
    for name in HEADERS + SOURCES[fmi]:
        shutil.copyfile(SOURCE_DIR / name, sources / name)
    if fmi == 3:
        root = etree.Element("fmiBuildDescription", fmiVersion="3.0")
        config = etree.SubElement(root, "BuildConfiguration", modelIdentifier=MODEL_IDENTIFIER)
        files = etree.SubElement(config, "SourceFileSet", language="C99", compilerOptions=C_FLAGS)
        for name in SOURCES[fmi]:
            etree.SubElement(files, "SourceFile", name=name)
        (sources / "buildDescription.xml").write_bytes(
            etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
        )


def _seconds(ns: int) -> str:
    """Integer ns as exact decimal seconds: 300000000 -> 0.3."""
    whole, frac = divmod(abs(ns), NS)
    text = f"{whole}.{frac:09d}".rstrip("0").rstrip(".")
    return f"-{text}" if ns < 0 else text


def _data(table: Table, interpolation: str) -> tuple[str, bytes, bytes]:
    """(token, table.csv, table.cfg) of the resources."""
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(["time", *table.columns])
    cells = []
    for col in table.columns.values():
        if col.interpolable:
            cells.append([repr(v) for v in col.values.astype(float).tolist()])
        elif col.type == "Boolean":
            cells.append(["1" if v else "0" for v in col.values.tolist()])
        else:
            cells.append([str(int(v)) for v in col.values.tolist()])
    times = [_seconds(t) for t in table.times_ns.tolist()]
    out.writelines(",".join(row) + "\n" for row in zip(times, *cells, strict=True))
    data = out.getvalue().encode()
    types = "".join(f"{c.type}\n" for c in table.columns.values())
    digest = hashlib.sha256(data + f"{interpolation}\n{types}".encode()).hexdigest()
    token = "{" + str(uuid.UUID(hex=digest[:32])) + "}"
    return token, data, f"{token}\n{interpolation}\n{types}".encode()


def _check(table: Table, fmi: int, where: str) -> None:
    """UserError for a column the FMU cannot hold."""
    for col in table.columns.values():
        if col.type in ("String", "Binary"):
            raise UserError(
                f"{where}: {table.label}: column {col.name!r} is a {col.type}; the table FMU holds "
                f"numbers and Booleans only"
            )
        if any(ch in col.name for ch in "\r\n"):
            raise UserError(f"{where}: {table.label}: column {col.name!r}: a name with a line break cannot be exported")
        if fmi == 2 and col.type not in _FMI2 and len(col.values):
            lo, hi = int(col.values.min()), int(col.values.max())
            if lo < _INT32[0] or hi > _INT32[1]:
                raise UserError(
                    f"{where}: {table.label}: column {col.name!r} ({col.type}): "
                    f"{lo if lo < _INT32[0] else hi} does not fit FMI 2.0's 32-bit Integer "
                    f"(export with --fmi 3)"
                )


def _model_description(table: Table, fmi: int, token: str, step_ns: int | None, interpolation: str = "linear") -> bytes:
    v2 = fmi == 2
    root = etree.Element(
        "fmiModelDescription",
        fmiVersion="2.0" if v2 else "3.0",
        modelName=MODEL_IDENTIFIER,
        description=f"Input table {table.label} ({interpolation})",
        generationTool=f"frictwin {package_version()}",
        variableNamingConvention="flat",
        **({"guid": token, "numberOfEventIndicators": "0"} if v2 else {"instantiationToken": token}),
    )
    cs = etree.SubElement(
        root, "CoSimulation", modelIdentifier=MODEL_IDENTIFIER, canHandleVariableCommunicationStepSize="true"
    )
    if v2:
        files = etree.SubElement(cs, "SourceFiles")
        for name in SOURCES[2]:
            etree.SubElement(files, "File", name=name)
    units = etree.SubElement(root, "UnitDefinitions")
    for name in sorted({"s"} | {c.unit for c in table.columns.values() if c.unit and c.interpolable}):
        etree.SubElement(units, "Unit", name=name)
    _enumerations(root, table, v2)
    categories = etree.SubElement(root, "LogCategories")
    etree.SubElement(
        categories, "Category", name="logStatusError", description="Errors: a bad table, a time outside it"
    )
    experiment = {"startTime": repr(int(table.times_ns[0]) / NS), "stopTime": repr(int(table.times_ns[-1]) / NS)}
    if step_ns:
        experiment["stepSize"] = repr(step_ns / NS)
    etree.SubElement(root, "DefaultExperiment", **experiment)
    _variables(etree.SubElement(root, "ModelVariables"), table, v2, interpolation)
    structure = etree.SubElement(root, "ModelStructure")
    n = len(table.columns)
    if v2:
        for kind in ("Outputs", "InitialUnknowns"):
            parent = etree.SubElement(structure, kind)
            for i in range(2, n + 2):  # 1-based indices of ScalarVariables: time is the first
                etree.SubElement(parent, "Unknown", index=str(i), dependencies="")
    else:
        for kind in ("Output", "InitialUnknown"):
            for i in range(1, n + 1):
                etree.SubElement(structure, kind, valueReference=str(i), dependencies="")
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _enumerations(root, table: Table, v2: bool) -> None:
    """An Enumeration type per Enumeration column, one item per value it takes (named by it)."""
    enums = [c for c in table.columns.values() if c.type == "Enumeration"]
    if not enums:
        return
    types = etree.SubElement(root, "TypeDefinitions")
    for col in enums:
        parent = etree.SubElement(types, "SimpleType" if v2 else "EnumerationType", name=f"{col.name}.values")
        parent = etree.SubElement(parent, "Enumeration") if v2 else parent
        for value in sorted(set(col.values.tolist())):
            etree.SubElement(parent, "Item", name=str(value), value=str(value))


def _variables(parent, table: Table, v2: bool, interpolation: str) -> None:
    """The independent time (value reference 0), then one output per column."""
    time = {
        "name": "time" if "time" not in table.columns else "table.time",
        "valueReference": "0",
        "causality": "independent",
        "variability": "continuous",
        "description": "Simulation time",
    }
    if v2:
        etree.SubElement(etree.SubElement(parent, "ScalarVariable", **time), "Real", unit="s")
    else:
        etree.SubElement(parent, "Float64", **time, unit="s")
    for vr, col in enumerate(table.columns.values(), start=1):
        moving = col.interpolable and interpolation == "linear"
        attrs = {
            "name": col.name,
            "valueReference": str(vr),
            "causality": "output",
            "variability": "continuous" if moving else "discrete",
            "description": col.description or f"column {col.name} of {table.path.name}",
        }
        extra = {"declaredType": f"{col.name}.values"} if col.type == "Enumeration" else {}
        if col.unit and col.interpolable:
            extra["unit"] = col.unit
        if v2:
            etree.SubElement(
                etree.SubElement(parent, "ScalarVariable", **attrs), _FMI2.get(col.type, "Integer"), **extra
            )
        else:
            etree.SubElement(parent, col.type, **attrs, **extra)


def _output_dir() -> Path:
    if not _OUT:
        _OUT.append(scratch_folder("table-fmu"))
        atexit.register(shutil.rmtree, _OUT[0], True)
    return _OUT[0]


def table_fmu(inst, fmi: int, scenario=None, out_dir: Path | None = None) -> tuple[Path, object]:
    """(the FMU file, its fmpy ModelDescription) of a scenario's table instance for FMI ``fmi``,
    written into ``out_dir`` (default: a temporary folder that lives as long as the process);
    with the ``scenario``, the table must cover its run, and its step is the default experiment's."""
    where = f"instances.{inst.name}.table"
    table = read_table(inst.table, inst.topic, inst.types, where)
    step_ns = None
    if scenario is not None:
        table.check_covers(scenario.start_ns, scenario.stop_ns, where)
        step_ns = scenario.step_ns
    _check(table, fmi, where)
    token, data, config = _data(table, inst.interpolation)
    model_description = _model_description(table, fmi, token, step_ns, inst.interpolation)
    lib = binary(fmi)
    path = (out_dir or _output_dir()) / inst.name / f"table-{inst.name}.fmu"
    path.parent.mkdir(parents=True, exist_ok=True)
    with scratch("table-stage") as staged:
        _stage(staged, fmi, model_description)
        (staged / "resources").mkdir()
        (staged / "resources" / "table.csv").write_bytes(data)
        (staged / "resources" / "table.cfg").write_bytes(config)
        (staged / "binaries" / _platform(fmi)).mkdir(parents=True)
        shutil.copyfile(lib, staged / "binaries" / _platform(fmi) / lib.name)
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
            for file in sorted(staged.rglob("*")):
                if file.is_file():
                    z.write(file, file.relative_to(staged).as_posix())
    return path, describe(path, where)
