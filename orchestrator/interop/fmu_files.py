"""The FMU files of a scenario's instances, for the exports (SSP archives, FMU containers)."""

from __future__ import annotations

from pathlib import Path

from orchestrator.cosim.fmu import describe, major
from orchestrator.errors import UserError
from orchestrator.paths import model_fmu


def instance_fmu(inst, fmi: int) -> tuple[Path, object]:
    """(FMU file, its model description) of a scenario instance for an export with FMI ``fmi``:
    the instance's own FMU, which must be of that version, or our model's; UserError if there is
    none."""
    where = f"instances.{inst.name}"
    if inst.fmu is not None:
        path = Path(inst.fmu)
        md = describe(path, f"{where}.fmu")
        if major(md) != fmi:
            raise UserError(f"{where}.fmu: {path} is an FMI {md.fmiVersion} FMU; this export writes FMI {fmi}.0 "
                            f"(--fmi {major(md)})")
        return path, md
    path = model_fmu(inst.model, fmi)
    if not path.exists():
        raise UserError(f"{where}.model: {path} does not exist (run 'make fmus' to build the FMUs)")
    return path, describe(path, f"{where}.model")
