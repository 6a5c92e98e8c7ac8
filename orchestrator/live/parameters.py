"""Foxglove parameters for a run's tunable parameters (the ``Parameters`` capability).

Every tunable scalar parameter (``controller.kp``) is a Foxglove parameter of that name with the
value in effect. A *set* hands each value to the run controls, which the master applies at the
next communication point; once applied the value is published to its subscribers. A fixed
parameter, an unknown name or a bad value is refused with an error status and the value still
in effect, and so is every change of a read-only run and of a connection the relay did not
mark as one that may change parameters (``live.relay``). The callbacks run on the server's
threads: they only read the table and queue requests, never call a slave.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable

from foxglove import Parameter, ParameterType, StatusLevel
from foxglove.websocket import ServerListener

from orchestrator.cosim.supervision.controls import Refused, RunControls, Tunable
from orchestrator.live.relay import MARK

BIND_WAIT = 5.0  # seconds a request before the run has started waits for the parameters


def parameter(p: Tunable, value=None) -> Parameter:
    """The Foxglove parameter of a tunable parameter (its value in effect unless ``value``)."""
    value = p.value if value is None else value
    kind = p.variable.fmi_type.kind
    if kind == "float":
        return Parameter(p.name, value=float(value), type=ParameterType.Float64)
    return Parameter(p.name, value=bool(value) if kind == "bool" else int(value))


class ParameterBridge(ServerListener):
    """The server listener for parameters (the SDK's defaults for the other callbacks):
    ``status(message, level)`` tells the clients; changes are accepted if ``tune``, from the
    clients whose first message set ``MARK`` to ``token`` (the relay's mark) only."""

    def __init__(
        self, controls: RunControls, status: Callable[[str, StatusLevel], None], tune: bool = False, token: str = ""
    ) -> None:
        self.controls, self.status, self.tune, self.token = controls, status, tune, token
        self.tuners: set[int] = set()  # the ids of the marked clients
        self.refused: list[str] = []  # every refusal, in words (for the tests and the run's notes)

    def _tunable(self) -> dict[str, Tunable]:
        return {name: p for name, p in self.controls.parameters.items() if p.tunable}

    def on_get_parameters(self, client, param_names: list[str], request_id: str | None = None) -> list[Parameter]:
        self.controls.bound.wait(BIND_WAIT)  # a client that connects before the run starts waits for it
        table = self._tunable()
        names = param_names or list(table)
        return [parameter(table[n]) for n in names if n in table]

    def _marked(self, client, parameters: list[Parameter]) -> bool:
        """Whether this is the relay's mark (then the client may change parameters from now on)."""
        if len(parameters) != 1 or parameters[0].name != MARK:
            return False
        value = parameters[0].get_value()
        if self.tune and self.token and isinstance(value, str) and hmac.compare_digest(value, self.token):
            self.tuners.add(client.id)
        return True

    def _forbidden(self, client) -> str:
        """Why this client may change nothing ('' if it may)."""
        if not self.tune:
            return "this run's live view is read-only (frictwin run --live-tune accepts changes)"
        if client.id not in self.tuners:
            return "changes need the run's secret (connect with the URL the run printed)"
        return ""

    def on_set_parameters(self, client, parameters: list[Parameter], request_id: str | None = None) -> list[Parameter]:
        if self._marked(client, parameters):
            return []
        forbidden = self._forbidden(client)
        self.controls.bound.wait(BIND_WAIT)
        reply = []
        for asked in parameters:
            p = self.controls.parameters.get(asked.name)
            try:
                if forbidden:
                    raise Refused(f"{asked.name}: {forbidden}")
                value = self.controls.request(asked.name, asked.get_value())
            except Refused as exc:
                self.refused.append(str(exc))
                self.status(f"frictwin: refused: {exc}", StatusLevel.Error)
                reply.append(parameter(p) if p is not None and p.tunable else Parameter(asked.name))
                continue
            reply.append(parameter(p, value))  # asked for: in effect from the next communication point
        return reply
