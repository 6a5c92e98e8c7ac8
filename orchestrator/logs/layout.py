"""The layout of a frictwin MCAP log (docs/log-layout.md#mcap-logs): what the writer, the
recorder, the importers and the reader agree on.

- one JSON channel per instance, topic ``/<instance>``, schema ``frictwin.<model>``: a
  jsonschema object with ``t`` (simulation time in seconds) and one number per signal, whose
  description ends with the unit;
- one message per communication point, ``{"t": <seconds>, "<signal>": <value>, ...}``, with
  log time = publish time = simulated time in integer ns;
- metadata ``frictwin.run`` (the run's description) or ``frictwin.import`` (where imported
  results come from), and ``frictwin.result`` once the writer finished: ``status`` (a
  ``RunStatus`` value), ``message``, ``samples``, ``end_time`` and, for runs, ``wall_seconds``;
- the scenario of a run as a TOML attachment.
"""

from __future__ import annotations

import json

from mcap.well_known import MessageEncoding, SchemaEncoding

RUN_METADATA = "frictwin.run"
RESULT_METADATA = "frictwin.result"
IMPORT_METADATA = "frictwin.import"
LIBRARY = "frictwin"  # the header's library field
SCHEMA_ENCODING, MESSAGE_ENCODING = SchemaEncoding.JSONSchema, MessageEncoding.JSON  # "jsonschema", "json"
SCENARIO_MEDIA_TYPE = "application/toml"


def topic(instance: str) -> str:
    """The topic of an instance's channel: ``/<instance>`` (a name given with its slash is kept)."""
    return instance if instance.startswith("/") else f"/{instance}"


def schema_name(model: str) -> str:
    return f"frictwin.{model}"


def schema(instance: str, model: str, signals) -> bytes:
    """The jsonschema of an instance's messages; ``signals`` have a name, a unit and a description."""
    props = {"t": {"type": "number", "description": "simulation time [s]"}}
    for sig in signals:
        unit = f" [{sig.unit}]" if sig.unit else ""
        props[sig.name] = {"type": "number", "description": f"{sig.description}{unit}"}
    return json.dumps({"title": f"{instance} ({model})", "type": "object", "properties": props,
                       "required": list(props)}).encode()


def message_template(signals) -> str:
    """A %-format of one message and its newline: the time's text, then each signal's value (%r)."""
    return "{\"t\":%s," + ",".join(f"\"{sig.name}\":%r" for sig in signals) + "}\n"


def result_metadata(status: str, message: str, samples: int, end_time: str,
                    wall_seconds: float | None = None) -> dict[str, str]:
    """The ``frictwin.result`` record: how the run (or the imported results) ended."""
    result = {"status": status, "message": message, "samples": str(samples), "end_time": end_time}
    if wall_seconds is not None:
        result["wall_seconds"] = f"{wall_seconds:.3f}"
    return result
