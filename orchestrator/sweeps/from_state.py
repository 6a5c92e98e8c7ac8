"""A sweep's ``from_state``: the saved state every run of an arm continues (``cosim.run.state``).

``check`` reads the state file and refuses, in one line naming the arm's field, a state of
another scenario (the arm's, with its stop time and step) and a swept or set name that a run
from a saved state cannot change (only tunable parameters and inputs change at its time).
"""

from __future__ import annotations

from pathlib import Path

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run import state
from orchestrator.cosim.run.state import SavedState
from orchestrator.errors import UserError


def check(
    file: Path, where: str, scenario: Path, overrides: dict, names: list[str], scales: dict[str, list[str]]
) -> SavedState:
    """The state every run of an arm continues, checked against the arm's scenario (with its
    ``overrides``: stop time and step) and its set and swept ``names``: only tunable parameters
    and inputs can change in it."""
    try:
        saved = state.read(file.resolve())
        s = sc.load(scenario)
        sc.apply_overrides(s, **overrides)
        state.check_scenario(saved, s)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    instances = saved.manifest["instances"]
    for name in names:
        for member in scales.get(name, [name]):
            inst, _, var = member.partition(".")
            settable = instances.get(inst, {}).get("settable")
            if settable is not None and var not in settable:
                raise UserError(
                    f'{where}: "{name}": {member} is not a tunable parameter or input of '
                    f"{instances[inst]['model']}, and a run from a saved state changes only those "
                    f"(tunable: {', '.join(settable) or 'none'})"
                )
    return saved
