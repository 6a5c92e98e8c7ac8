"""What the Python stepper and the C runtime share: variable kinds and types, instance modes,
log categories, the communication-point tolerance and the one table of which call is allowed in
which mode.

This module is the source: :func:`c_header` prints it as ``fw_fmi.h``, which the builder
writes next to the runtime in every FMU, so the two implementations cannot drift apart.
"""

from __future__ import annotations

import threading
from enum import Enum, IntEnum, StrEnum, auto

#: no fused multiply-add: the binaries must round exactly as the Python stepper does
C_FLAGS = "-O2 -ffp-contract=off"

#: held around every fmpy call that validates a modelDescription against the FMI XSD: libxml2 cannot parse
#: schemas in two threads at once ("the given type is not a built-in type"), as a sweep worker's threads would
FMPY_SCHEMA_LOCK = threading.Lock()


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


class VariableType(StrEnum):
    """The FMI type of a variable (FMI 2 names). ``code`` is the C runtime's ``FW_TYPE_*``."""

    REAL = "Real"
    INTEGER = "Integer"  # 32 bits: fmi2Integer, fmi3Int32
    BOOLEAN = "Boolean"
    STRING = "String"
    ENUMERATION = "Enumeration"  # fmi2Get/SetInteger, fmi3Get/SetInt64

    @property
    def code(self) -> str:
        return self.value[0].lower()

    @property
    def fmi3(self) -> str:
        """The name in FMI 3.0."""
        return {"Real": "Float64", "Integer": "Int32"}.get(self.value, self.value)

    @property
    def numeric(self) -> bool:
        """Held as a number in the value array (all but String)."""
        return self is not VariableType.STRING


#: the range of an FMI 2 Integer / FMI 3 Int32
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1

#: doStep's communication point must equal the instance's time within this relative tolerance (absolute
#: below 1 s) and half the step: importers compute t0 + k*h, which differs from t + h by rounding only
TIME_TOLERANCE = 1e-9


class Mode(IntEnum):
    """The state of an instance (``FwMode`` in C)."""

    INSTANTIATED = 0
    INITIALIZATION = 1
    STEP = 2
    TERMINATED = 3
    ERROR = 4
    EVENT = 5  # Model Exchange: event mode (after initialisation, at events)
    CONTINUOUS = 6  # Model Exchange: continuous-time mode (the importer integrates)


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
    ENTER_EVENT = auto()  # Model Exchange from here on
    ENTER_CONTINUOUS = auto()
    UPDATE_DISCRETE = auto()  # newDiscreteStates (FMI 2), updateDiscreteStates (FMI 3)
    SET_TIME = auto()
    SET_STATES = auto()  # setContinuousStates, completedIntegratorStep


_BEFORE_STEP = frozenset({Mode.INSTANTIATED, Mode.INITIALIZATION})
_MODEL_EXCHANGE = frozenset({Mode.EVENT, Mode.CONTINUOUS})

#: The modes in which each call is allowed. Every call not listed (get, terminate, reset,
#: FMU state) is allowed in every mode; variables of other kinds can never be set.
ALLOWED: dict[Call, frozenset[Mode]] = {
    Call.SETUP: frozenset({Mode.INSTANTIATED}),
    Call.ENTER_INITIALIZATION: frozenset({Mode.INSTANTIATED}),
    Call.EXIT_INITIALIZATION: frozenset({Mode.INITIALIZATION}),
    Call.DO_STEP: frozenset({Mode.STEP}),
    Call.SET_FIXED: _BEFORE_STEP,
    Call.SET_TUNABLE: _BEFORE_STEP | {Mode.STEP, Mode.EVENT},
    Call.SET_INPUT: _BEFORE_STEP | {Mode.STEP} | _MODEL_EXCHANGE,
    Call.ENTER_EVENT: _MODEL_EXCHANGE,
    Call.ENTER_CONTINUOUS: frozenset({Mode.EVENT}),
    Call.UPDATE_DISCRETE: frozenset({Mode.EVENT}),
    Call.SET_TIME: _MODEL_EXCHANGE,
    Call.SET_STATES: frozenset({Mode.CONTINUOUS}),
}

#: The call that sets a variable of each kind.
SETTER = {
    VariableKind.FIXED: Call.SET_FIXED,
    VariableKind.TUNABLE: Call.SET_TUNABLE,
    VariableKind.INPUT: Call.SET_INPUT,
}


def settable_in(kind: VariableKind) -> frozenset[Mode]:
    """The modes in which a variable of this kind can be set."""
    call = SETTER.get(kind)
    return ALLOWED[call] if call else frozenset()


def c_header() -> str:
    """``fw_fmi.h``: this module printed as C."""
    kinds = "\n".join(f"#define FW_KIND_{k.name} '{k.value}'" for k in VariableKind)
    types = "\n".join(f"#define FW_TYPE_{t.name} '{t.code}'" for t in VariableType)
    type_names = "".join(f'(type) == FW_TYPE_{t.name} ? "{t.value}" : ' for t in VariableType)
    modes = ",\n".join(f"    FW_MODE_{m.name} = {m.value}" for m in Mode)
    categories = "\n".join(f'#define FW_LOG_{c.name} "{c.value}"' for c in LogCategory)
    width = max(len(call.name) for call in ALLOWED)
    allowed = "\n".join(
        f"#define FW_ALLOWED_{call.name:<{width}} ({' | '.join(f'FW_IN({m.name})' for m in sorted(modes))})"
        for call, modes in ALLOWED.items()
    )
    settable = "".join(
        f"    (kind) == FW_KIND_{kind.name} ? FW_ALLOWED(inst, {call.name}) : \\\n" for kind, call in SETTER.items()
    )
    return f"""\
/* Generated from components/core/fmi.py, the tables the Python stepper uses too. Do not edit. */
#ifndef FW_FMI_H
#define FW_FMI_H

/* variable kinds: what may set a variable, and when (see FW_SETTABLE) */
{kinds}

/* variable types; Integer is 32 bits, Enumeration is read and written as an integer */
{types}
#define FW_TYPE_NAME(type) ({type_names}"?")
#define FW_INT32_MIN ({INT32_MIN}.0)
#define FW_INT32_MAX {INT32_MAX}.0

/* doStep: tolerance of the communication point, relative to the current time */
#define FW_TIME_TOLERANCE {TIME_TOLERANCE!r}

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
