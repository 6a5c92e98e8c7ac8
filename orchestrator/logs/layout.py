"""The layout of a frictwin MCAP log (docs/log-format.md#mcap-logs): what the writer, the
recorder, the importers and the reader agree on.

One channel per instance (topic ``/<instance>``, a jsonschema object typed by the signals' FMI
types, or ROS 2 CDR with ``--encoding cdr``), one message per communication point with log time
= publish time = simulated ns, the metadata ``frictwin.run`` / ``frictwin.import`` and
``frictwin.result``, the scenario as a TOML attachment, and ``/frictwin/events`` in a run whose
parameters could be changed while it ran.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding

from orchestrator.cosim.timebase import NS

RUN_METADATA = "frictwin.run"
RESULT_METADATA = "frictwin.result"
IMPORT_METADATA = "frictwin.import"
LIBRARY = "frictwin"  # the header's library field
SCHEMA_ENCODING, MESSAGE_ENCODING = SchemaEncoding.JSONSchema, MessageEncoding.JSON  # "jsonschema", "json"
SCENARIO_MEDIA_TYPE = "application/toml"
ENCODINGS = ("json", "cdr")  # frictwin run --encoding
CDR_SCHEMA_ENCODING, CDR_MESSAGE_ENCODING = SchemaEncoding.ROS2, MessageEncoding.CDR  # "ros2msg", "cdr"
CDR_LE = b"\x00\x01\x00\x00"  # the CDR encapsulation header: little-endian plain CDR, options 0
TIME_DESCRIPTION = "simulation time [s]"  # the messages' field t
_UNIT = re.compile(r"\[([^\[\]]+)\]\s*$")  # the unit a description or a ros2msg comment ends in
# a ROS 2 field name: lower case letters, digits and single underscores, starting with a letter, not ending in one
_ROS2_FIELD = re.compile(r"^(?!.*__)[a-z](?:[a-z0-9_]*[a-z0-9])?$")


def topic(instance: str) -> str:
    """The topic of an instance's channel: ``/<instance>`` (a name given with its slash is kept)."""
    return instance if instance.startswith("/") else f"/{instance}"


def schema_name(model: str) -> str:
    return f"frictwin.{model}"


def cdr_schema_name(model: str) -> str:
    """``frictwin/msg/<Model>``: a ROS 2 resource name (the model's letters and digits, capitalised)."""
    name = re.sub(r"[^A-Za-z0-9]", "", model) or "Model"
    return f"frictwin/msg/{name[0].upper()}{name[1:]}" if name[0].isalpha() else f"frictwin/msg/M{name}"


def cdr_fields(signals) -> list[str] | None:
    """The field names of a channel's CDR messages (``t`` first), or None when the channel
    cannot be CDR (a signal not a Float64 scalar, or a name that is not a ros2msg identifier)."""
    names = ["t"]
    for sig in signals:
        if signal_type(sig) != ("Float64", ()) or not _ROS2_FIELD.match(sig.name) or sig.name in names:
            return None
        names.append(sig.name)
    return names


def ros2msg(fields: list[str], signals=()) -> bytes:
    """The ros2msg definition of a channel of float64 fields (``cdr_fields``): one line each,
    with the signal's description and unit as a comment (``float64 x1  # angle [rad]``, as ROS
    messages give units) where ``signals`` have them."""
    notes = {"t": TIME_DESCRIPTION} | {sig.name: _described(sig) for sig in signals}
    lines = []
    for name in fields:
        note = " ".join(notes.get(name, "").split())  # one line
        lines.append(f"float64 {name}  # {note}\n" if note else f"float64 {name}\n")
    return "".join(lines).encode()


def ros2msg_notes(text: bytes) -> dict[str, str]:
    """Field -> its comment (``t`` aside) in a ros2msg definition: what ``ros2msg`` writes, the
    description and ``[unit]``."""
    notes = {}
    try:
        lines = text.decode().splitlines()
    except UnicodeDecodeError:
        return notes
    for line in lines:
        code, _, comment = line.partition("#")
        parts = code.split()
        if len(parts) >= 2 and parts[1] != "t" and "=" not in code and comment.strip():
            notes[parts[1]] = comment.strip()
    return notes


def ros2msg_units(text: bytes) -> dict[str, str]:
    """Field -> unit (``t`` aside) of a ros2msg definition whose field comments end in ``[unit]``."""
    return {name: found.group(1) for name, note in ros2msg_notes(text).items() if (found := _UNIT.search(note))}


def ros2msg_fields(text: bytes) -> list[str] | None:
    """The field names of a ros2msg definition holding float64 scalars only (comments, blank
    lines and constants aside), or None for anything else (another type, arrays, nested
    definitions): what ``cdr_dtype`` can decode."""
    names = []
    try:
        lines = text.decode().splitlines()
    except UnicodeDecodeError:
        return None
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("==="):
            break  # definitions of nested types follow: none is used by float64 fields
        parts = line.split(None, 2)
        if "=" in line:
            continue  # a constant ("float64 PI=3.14") is not a field
        if len(parts) < 2 or parts[0] != "float64" or not _ROS2_FIELD.match(parts[1]):
            return None
        names.append(parts[1])  # a default value after the name ("float64 x 0.5") changes nothing
    return names or None


def cdr_dtype(fields: list[str]) -> np.dtype:
    """A CDR message of float64 fields as a numpy record: the encapsulation, then the fields."""
    return np.dtype([("encapsulation", "V4"), *[(name, "<f8") for name in fields]])


def signal_type(sig) -> tuple[str, tuple[int, ...]]:
    """(FMI type, shape) of a signal; signals without them (imported results) are Float64 scalars."""
    return getattr(sig, "type", "Float64"), tuple(getattr(sig, "shape", ()) or ())


def _value_schema(vtype: str) -> dict:
    if vtype in ("Float64", "Float32"):
        return {"type": "number"}
    if vtype == "Boolean":
        return {"type": "boolean"}
    if vtype == "String":
        return {"type": "string"}
    if vtype == "Binary":
        return {"type": "string", "contentEncoding": "base64"}
    return {"type": "integer"}


def _described(sig) -> str:
    """A signal's description with its unit: ``angle [rad]``."""
    return f"{sig.description} [{sig.unit}]" if sig.unit else sig.description


def schema(instance: str, model: str, signals) -> bytes:
    """The jsonschema of an instance's messages; ``signals`` have a name, a unit, a description
    and optionally an FMI ``type`` and a ``shape``. A field with a unit says it twice: as the
    keyword ``"unit"`` (machine-readable) and at the end of its description."""
    props = {"t": {"type": "number", "unit": "s", "description": TIME_DESCRIPTION}}
    for sig in signals:
        vtype, shape = signal_type(sig)
        prop = _value_schema(vtype)
        if shape:
            n = math.prod(shape)
            prop = {"type": "array", "items": prop, "minItems": n, "maxItems": n, "x-shape": list(shape)}
        if sig.unit:
            prop["unit"] = sig.unit
        props[sig.name] = {**prop, "description": _described(sig)}
    return json.dumps(
        {"title": f"{instance} ({model})", "type": "object", "properties": props, "required": list(props)}
    ).encode()


def schema_units(schema: dict, prefix: str = "", legacy: bool | None = None) -> dict[str, str]:
    """Field -> unit of a jsonschema object: each property's ``"unit"``; in a schema without the
    keyword (logs written before it, other writers) the ``[unit]`` a description ends in. Nested
    objects' fields are dotted, as the reader names them."""
    units: dict[str, str] = {}
    props = schema.get("properties") if isinstance(schema, dict) else None
    if not isinstance(props, dict):
        return units
    if legacy is None:
        legacy = not (isinstance(props.get("t"), dict) and "unit" in props["t"])
    for key, prop in props.items():
        if not isinstance(prop, dict) or (not prefix and key == "t"):
            continue
        name = f"{prefix}{key}"
        if isinstance(prop.get("properties"), dict):
            units.update(schema_units(prop, f"{name}.", legacy))
            continue
        unit, text = prop.get("unit"), prop.get("description")
        found = _UNIT.search(text) if legacy and isinstance(text, str) else None
        if isinstance(unit, str) and unit:
            units[name] = unit
        elif found:
            units[name] = found.group(1)
    return units


def schema_descriptions(schema: dict) -> dict[str, str]:
    """Field -> description (``t`` aside) of a jsonschema object's properties."""
    props = schema.get("properties") if isinstance(schema, dict) else None
    return {
        k: p["description"]
        for k, p in (props.items() if isinstance(props, dict) else ())
        if isinstance(p, dict) and isinstance(p.get("description"), str) and k != "t"
    }


def channel_schema(instance: str, model: str, signals, cdr: tuple[str, ...] = ()) -> tuple[str, str, bytes, str]:
    """(schema name, schema encoding, schema, message encoding) of an instance's channel: JSON
    with its jsonschema, or with ``cdr`` (its ros2msg fields, ``cdr_fields``) ROS 2 CDR. The log
    and the live view declare their channels alike."""
    if cdr:
        return cdr_schema_name(model), CDR_SCHEMA_ENCODING, ros2msg(list(cdr), signals), CDR_MESSAGE_ENCODING
    return schema_name(model), SCHEMA_ENCODING, schema(instance, model, signals), MESSAGE_ENCODING


EVENTS_TOPIC = "/frictwin/events"
EVENTS_SCHEMA_NAME = "frictwin.ParameterChange"


def events_schema() -> bytes:
    """The jsonschema of ``/frictwin/events``: a parameter changed while the run went on."""
    value = {"type": ["number", "integer", "boolean"]}
    props = {
        "t": {"type": "number", "unit": "s", "description": "simulation time the change took effect at [s]"},
        "name": {"type": "string", "description": "the parameter, instance.variable"},
        "old": {**value, "description": "the value before"},
        "new": {**value, "description": "the value from t on"},
        "received_t": {
            "type": "number",
            "unit": "s",
            "description": "simulation time of the communication point under way when the change was asked for [s]",
        },
    }
    return json.dumps(
        {"title": "parameter change", "type": "object", "properties": props, "required": list(props)}
    ).encode()


def event_message(t_ns: int, name: str, old, new, received_ns: int) -> bytes:
    """One ``/frictwin/events`` message (floats as ``repr`` writes them, like every message)."""
    return json.dumps(
        {"t": t_ns / NS, "name": name, "old": old, "new": new, "received_t": received_ns / NS}, separators=(",", ":")
    ).encode()


def message_template(signals) -> str:
    """A %-format of one message and its newline: the time's text, then each signal's values:
    ``%r`` per float element, ``%s`` per other element (its JSON text), arrays as lists. Keys
    are JSON-encoded (and ``%`` escaped), whatever characters the names hold."""
    parts = []
    for sig in signals:
        vtype, shape = signal_type(sig)
        element = "%r" if vtype in ("Float64", "Float32") else "%s"
        value = "[" + ",".join([element] * math.prod(shape)) + "]" if shape else element
        parts.append(json.dumps(sig.name).replace("%", "%%") + ":" + value)
    return '{"t":%s' + "".join("," + p for p in parts) + "}\n"


def result_metadata(
    status: str, message: str, samples: int, end_time: str, wall_seconds: float | None = None
) -> dict[str, str]:
    """The ``frictwin.result`` record: how the run (or the imported results) ended."""
    result = {"status": status, "message": message, "samples": str(samples), "end_time": end_time}
    if wall_seconds is not None:
        result["wall_seconds"] = f"{wall_seconds:.3f}"
    return result
