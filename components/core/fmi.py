"""What the Python stepper and the C runtime share: variable kinds, instance modes, log
categories and the one table of which call is allowed in which mode.

This module is the source: :func:`c_header` prints it as ``fw_fmi.h``, which the builder
writes next to the runtime in every FMU, so the two implementations cannot drift apart.
"""

from __future__ import annotations

from enum import Enum, IntEnum, StrEnum, auto


class VariableKind(StrEnum):
    """What may set a variable, and when. The values are the C runtime's ``FW_KIND_*``."""

    FIXED = "f"  # parameter that enters initial values: settable until initialisation ends
    TUNABLE = "t"  # parameter settable at any communication point
    INPUT = "i"
    OUTPUT = "o"
    LOCAL = "l"
    TIME = "x"

    @property
    def set_by_importer(self) -> bool:
        """Inputs and parameters: checked to be finite before they are used."""
        return self in (VariableKind.FIXED, VariableKind.TUNABLE, VariableKind.INPUT)


class Mode(IntEnum):
    """The state of an instance (``FwMode`` in C)."""

    INSTANTIATED = 0
    INITIALIZATION = 1
    STEP = 2
    TERMINATED = 3
    ERROR = 4


class LogCategory(StrEnum):
    """Log categories the FMUs declare in modelDescription.xml and log under."""

    ERROR = "logStatusError"
    DIVERGENCE = "logDivergence"
    ALL = "logAll"


CATEGORY_DESCRIPTIONS = {
    LogCategory.ERROR: "Errors: non-finite inputs or parameters, misuse of the API",
    LogCategory.DIVERGENCE: "Divergence: a state or variable became non-finite, or the integrator failed",
    LogCategory.ALL: "Everything",
}


class Call(Enum):
    """The calls whose validity depends on the mode."""

    SETUP = auto()  # setupExperiment (FMI 2), the first half of enterInitializationMode (FMI 3)
    ENTER_INITIALIZATION = auto()
    EXIT_INITIALIZATION = auto()
    DO_STEP = auto()
    SET_FIXED = auto()
    SET_TUNABLE = auto()
    SET_INPUT = auto()


_BEFORE_STEP = frozenset({Mode.INSTANTIATED, Mode.INITIALIZATION})

#: The modes in which each call is allowed. Every call not listed (get, terminate, reset,
#: FMU state) is allowed in every mode; variables of other kinds can never be set.
ALLOWED: dict[Call, frozenset[Mode]] = {
    Call.SETUP: frozenset({Mode.INSTANTIATED}),
    Call.ENTER_INITIALIZATION: frozenset({Mode.INSTANTIATED}),
    Call.EXIT_INITIALIZATION: frozenset({Mode.INITIALIZATION}),
    Call.DO_STEP: frozenset({Mode.STEP}),
    Call.SET_FIXED: _BEFORE_STEP,
    Call.SET_TUNABLE: _BEFORE_STEP | {Mode.STEP},
    Call.SET_INPUT: _BEFORE_STEP | {Mode.STEP},
}

#: The call that sets a variable of each kind.
SETTER = {VariableKind.FIXED: Call.SET_FIXED, VariableKind.TUNABLE: Call.SET_TUNABLE,
          VariableKind.INPUT: Call.SET_INPUT}


def settable_in(kind: VariableKind) -> frozenset[Mode]:
    """The modes in which a variable of this kind can be set."""
    call = SETTER.get(kind)
    return ALLOWED[call] if call else frozenset()


def c_header() -> str:
    """``fw_fmi.h``: this module printed as C."""
    kinds = "\n".join(f"#define FW_KIND_{k.name} '{k.value}'" for k in VariableKind)
    modes = ",\n".join(f"    FW_MODE_{m.name} = {m.value}" for m in Mode)
    categories = "\n".join(f'#define FW_LOG_{c.name} "{c.value}"' for c in LogCategory)
    width = max(len(call.name) for call in ALLOWED)
    allowed = "\n".join(
        f"#define FW_ALLOWED_{call.name:<{width}} ({' | '.join(f'FW_IN({m.name})' for m in sorted(modes))})"
        for call, modes in ALLOWED.items())
    settable = "".join(f"    (kind) == FW_KIND_{kind.name} ? FW_ALLOWED(inst, {call.name}) : \\\n"
                       for kind, call in SETTER.items())
    return f"""\
/* Generated from components/core/fmi.py, the tables the Python stepper uses too. Do not edit. */
#ifndef FW_FMI_H
#define FW_FMI_H

/* variable kinds: what may set a variable, and when (see FW_SETTABLE) */
{kinds}

typedef enum {{
{modes}
}} FwMode;

/* log categories, declared in modelDescription.xml */
{categories}

/* The modes in which each call is allowed, one bit per mode. Every other call (get,
 * terminate, reset, FMU state) is allowed in every mode. */
#define FW_IN(mode) (1u << FW_MODE_##mode)
{allowed}
#define FW_ALLOWED(inst, call) ((FW_ALLOWED_##call >> (inst)->mode) & 1u)

/* whether a variable of this kind can be set now; outputs, locals and time never */
#define FW_SETTABLE(inst, kind) ( \\
{settable}    0u)

#endif
"""
