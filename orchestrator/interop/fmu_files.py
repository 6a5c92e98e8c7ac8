"""The FMU files of a scenario's instances, for the exports (SSP archives, FMU containers)."""

from __future__ import annotations

from pathlib import Path

from orchestrator.cosim.fmi.model_description import describe, major
from orchestrator.errors import UserError
from orchestrator.interop.table_fmu.builder import table_fmu
from orchestrator.paths import model_fmu


def instance_fmu(inst, fmi: int, scenario=None) -> tuple[Path, object]:
    """(FMU file, its model description) of a scenario instance for an export with FMI ``fmi``:
    the instance's own FMU, which must be of that version, our model's, or for an input table a
    table FMU written for it (checked to cover the ``scenario``'s run when given); UserError if
    there is none."""
    where = f"instances.{inst.name}"
    if inst.table is not None:
        return table_fmu(inst, fmi, scenario)
    if inst.fmu is not None:
        path = Path(inst.fmu)
        md = describe(path, f"{where}.fmu")
        if major(md) != fmi:
            raise UserError(
                f"{where}.fmu: {path} is an FMI {md.fmiVersion} FMU; this export writes FMI {fmi}.0 (--fmi {major(md)})"
            )
        return path, md
    path = model_fmu(inst.model, fmi)
    if not path.exists():
        raise UserError(f"{where}.model: {path} does not exist ('frictwin build' builds ours)")
    return path, describe(path, f"{where}.model")
