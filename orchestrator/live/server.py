"""The live view: a Foxglove WebSocket server (foxglove-sdk) as an observer of the master.

It serves the log's channels while the run goes on, each message the very bytes the recorder
writes, plus ``/frictwin/events`` when parameters can be set (``live.parameters``). A paced run
sends every communication point, a batch per ~20 ms of wall time, and drops the oldest messages
of a client that cannot keep up (``BACKLOG``) rather than wait; a run at full speed sends evenly
spread points, within ``FULL_SPEED_RATE`` and ``BUDGET``. Nothing is formatted for a channel
nobody subscribes to. Clients reach the SDK's server through ``live.relay``, which checks each
handshake (``live.access``: the Origin, the run's secret).
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Callable

import numpy as np

from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.live.access import Access, is_loopback
from orchestrator.live.options import DEFAULT_HOST, DEFAULT_PORT
from orchestrator.live.relay import BROWSER_REFUSED, Relay, mark_frame
from orchestrator.logs import layout
from orchestrator.logs.log_file import channel_format, format_payloads

FULL_SPEED_RATE = 1000  # at most this many communication points per second of wall time at full speed
BUDGET = 0.03  # and at most this share of the run's wall time spent publishing (at full speed)
BACKLOG = 8192  # messages queued per client before the oldest are dropped


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` (``8765``, ``0.0.0.0:8765``, ``[::1]:8765``); UserError names the option."""
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or DEFAULT_HOST
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UserError(f"--live {text}: expected [HOST:]PORT with a port 0..65535 (0: any free port)")
    return host, int(port)


class LiveServer(Observer):
    """Serves a run to Foxglove clients; ``start`` before the run, ``close`` after it."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        controls=None,
        paced: bool = False,
        rate: float = FULL_SPEED_RATE,
        encoding: str = "json",
        announce: Callable[[str], None] | None = None,
        access: Access | None = None,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        import foxglove

        self.host, self.port, self.controls, self.paced, self.rate = host, port, controls, paced, rate
        self.announce = announce  # hears the URL once the server listens (at the run's begin)
        self.access = access or Access()
        self.warn = warn  # hears, before the run, that an address is reachable from the network
        self.token = secrets.token_hex(16)  # the relay's mark of connections that may change parameters
        self.relay: Relay | None = None
        self.inner_port: int | None = None  # the SDK server's loopback port
        self.encoding = encoding  # the log's (frictwin run --encoding): read at the run's begin
        self.context = foxglove.Context()
        self.server = None
        self.bridge = None
        self.channels: list = []
        self.offered = self.sent = 0  # communication points handed to the view / published
        self.spent = 0.0  # seconds spent publishing them
        self.changes = 0

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}{self.access.query()}"

    def start(self) -> None:
        """Listen at the address before the run (``port`` 0: a free port is chosen, then
        ``port`` is that one); connections are served from the run's ``begin``."""
        try:
            self.relay = Relay(self.host, self.port, self.access)
        except OSError as exc:
            raise self._cannot(exc.strerror or exc) from None
        self.port = self.relay.port
        if self.warn is not None and not is_loopback(self.host):
            changes = "; changes need the URL's secret, which travels unencrypted" if self.access.tune else ""
            self.warn(
                f"--live {self.host}:{self.port} is reachable from the network: anyone who can connect "
                f"to it watches the run{changes}"
            )

    def _cannot(self, why) -> UserError:
        return UserError(f"--live {self.host}:{self.port}: cannot serve the live view: {why}")

    def _listen(self) -> None:
        """Start the server once the channels exist (at ``begin``): foxglove-sdk may advertise a
        channel added while a client connects without registering it for that client, which then
        cannot subscribe to it ("Unknown channel ID")."""
        import foxglove
        from foxglove import Capability

        from orchestrator.live.parameters import ParameterBridge

        capabilities = []
        if self.controls is not None:
            self.bridge = ParameterBridge(self.controls, self._status, self.access.tune, self.token)
            capabilities.append(Capability.Parameters)
        problem = None
        for port in (*BROWSER_REFUSED, 0):  # the first free one (0: any port)
            try:
                self.server = foxglove.start_server(
                    name="frictwin",
                    host="127.0.0.1",
                    port=port,
                    capabilities=capabilities,
                    server_listener=self.bridge,
                    context=self.context,
                    message_backlog_size=BACKLOG,
                )
                break
            except Exception as exc:  # the SDK raises RuntimeError for a port in use
                problem = exc
        else:
            raise self._cannot(problem) from None
        self.inner_port = self.server.port
        self.relay.serve(self.inner_port, mark_frame(self.token))
        if self.announce is not None:
            how = "may change parameters" if self.access.tune else "read-only: --live-tune accepts changes"
            self.announce(f"live view: {self.url} (Foxglove: Open connection -> Foxglove WebSocket; {how})")

    def _status(self, message: str, level) -> None:
        if self.server is not None:
            self.server.publish_status(message, level)

    def close(self) -> None:
        """Stop serving (the SDK's server closes its connections, then the relay); never raises."""
        server, self.server = self.server, None
        if server is not None:
            try:
                server.stop()
            except Exception:
                pass
        if self.relay is not None:
            self.relay.close()

    # -- the observer ------------------------------------------------------------------

    def begin(self, info: RunInfo) -> None:
        import foxglove

        signals = info.system.signals()
        self.formats, self.channels = [], []
        for inst, cols in info.columns.items():
            model = info.system.slaves[inst].model
            fmt = channel_format(signals[inst], [slot for _, slot in cols], self.encoding)
            name, schema_encoding, data, encoding = layout.channel_schema(inst, model, signals[inst], fmt.cdr)
            schema = foxglove.Schema(name=name, encoding=schema_encoding, data=data)
            self.channels.append(
                foxglove.Channel(layout.topic(inst), schema=schema, message_encoding=encoding, context=self.context)
            )
            self.formats.append(fmt)
        self.events = None
        if self.controls is not None:
            schema = foxglove.Schema(
                name=layout.EVENTS_SCHEMA_NAME, encoding=layout.SCHEMA_ENCODING, data=layout.events_schema()
            )
            self.events = foxglove.Channel(
                layout.EVENTS_TOPIC, schema=schema, message_encoding=layout.MESSAGE_ENCODING, context=self.context
            )
        self._listen()
        self.objects = getattr(info.system, "objects", None)
        self.budget, self.clock = 0.0, time.perf_counter()
        self.began = self.clock

    def _rows(self, n: int) -> np.ndarray | slice | None:
        """The rows of a batch to publish: all when paced; else within the rate and the budget."""
        if self.paced:
            return slice(None)
        now = time.perf_counter()
        self.budget = min(self.rate, self.budget + (now - self.clock) * self.rate)  # at most one second's worth
        self.clock = now
        allowed = self.budget
        if self.spent > 0:  # what the budget of wall time still affords, at the cost per point so far
            allowed = min(allowed, (BUDGET * (now - self.began) - self.spent) * self.sent / self.spent)
        if allowed < 1:
            return None
        stride = max(1, math.ceil(n / int(allowed)))
        rows = np.arange(stride - 1, n, stride)
        self.budget -= len(rows)
        return rows

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        self.offered += len(times_ns)
        wanted = [i for i, channel in enumerate(self.channels) if channel.has_sinks()]
        if not wanted:
            return
        rows = self._rows(len(times_ns))
        if rows is None:
            return
        began = time.perf_counter()
        times, block = times_ns[rows], values[rows]
        payloads = format_payloads([self.formats[i] for i in wanted], times, block, self.objects)
        stamps = times.tolist()
        for i, messages in zip(wanted, payloads, strict=True):
            log = self.channels[i].log
            for stamp, message in zip(stamps, messages, strict=True):
                log(message, log_time=stamp)
        self.sent += len(stamps)
        self.spent += time.perf_counter() - began

    def changed(self, change) -> None:
        """A parameter change the master applied: on ``/frictwin/events`` and to the parameter's
        subscribers (a refused one: an error status and the value still in effect)."""
        from foxglove import StatusLevel

        from orchestrator.live.parameters import parameter

        p = self.controls.parameters[change.name]
        if change.error:
            self._status(
                f"frictwin: {change.name} = {change.new!r} refused by the instance: {change.error}", StatusLevel.Error
            )
        else:
            self.changes += 1
            self.events.log(
                layout.event_message(change.t_ns, change.name, change.old, change.new, change.received_ns),
                log_time=change.t_ns,
            )
        if self.server is not None:
            self.server.publish_parameter_values([parameter(p)])

    def end(self, result: Result) -> None:
        from foxglove import StatusLevel

        if self.relay is not None and self.relay.refused:
            n = len(self.relay.refused)
            result.notes.append(f"live view: refused {n} connection{'s' if n > 1 else ''}: {self.relay.refused[0]}")
        if self.inner_port is not None and self.inner_port not in BROWSER_REFUSED:
            result.notes.append(
                f"live view: every port browsers refuse was taken; web pages that find port {self.inner_port} "
                f"on this machine can watch the run"
            )
        if not self.paced and self.sent < self.offered:
            result.notes.append(
                f"live view: {self.sent} of {self.offered} communication points sent to "
                f"subscribers (full speed: at most {self.rate:g} per second of wall time, within "
                f"{BUDGET:.0%} of it)"
            )
        self._status(f"frictwin: run {result.status} at t={result.end_ns / NS:g} s", StatusLevel.Info)
