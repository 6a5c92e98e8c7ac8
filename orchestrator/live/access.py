"""Who may watch and who may change a run served live: the checks of each WebSocket handshake.

A browser names the page that opens a connection in the ``Origin`` header; native clients send
none. A handshake with an ``Origin`` that is not the Foxglove app's (``FOXGLOVE_ORIGINS``) or one
given with ``--live-origin`` is refused, so a web page cannot reach the run from the user's
browser. A run started with ``--live-tune`` has a per-run secret, part of the URL it prints
(``?secret=``): only a connection that presented it may change parameters; a wrong secret is
refused at the handshake; every other admitted connection watches (docs/live-view.md, "Who may connect").
"""

from __future__ import annotations

import hmac
import ipaddress
import re
import secrets
import socket
from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

from orchestrator.errors import UserError

#: the origins the Foxglove app's pages send: its web app (and its former name), and file pages
#: (desktop apps served from files: Foxglove Studio, Lichtblick)
FOXGLOVE_ORIGINS = ("https://app.foxglove.dev", "https://studio.foxglove.dev", "file://")
SECRET_PARAMETER = "secret"  # the URL's query parameter holding the run's secret
_ORIGIN = re.compile(r"(null|file://|[a-z][a-z0-9+.-]*://[^/?#\s]+)")


def normal_origin(text: str) -> str:
    """An origin as browsers send it, lower-cased without a trailing slash; '' if it is none."""
    origin = text.strip().lower().rstrip("/") if text.strip().lower() != "file://" else "file://"
    return origin if _ORIGIN.fullmatch(origin) else ""


def check_origins(values: list[str] | None) -> tuple[str, ...]:
    """The ``--live-origin`` values, checked: each ``scheme://host[:port]`` (or ``null``)."""
    out = []
    for value in values or []:
        origin = normal_origin(value)
        if not origin:
            raise UserError(
                f"--live-origin {value}: expected an origin as a browser sends it, scheme://host[:port] "
                f"(https://example.org:8080)"
            )
        out.append(origin)
    return tuple(out)


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` names is a loopback one (reachable from this machine only)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except OSError:
        return False
    addresses = {info[4][0].split("%")[0] for info in infos}
    return bool(addresses) and all(ipaddress.ip_address(a).is_loopback for a in addresses)


@dataclass
class Access:
    """The run's policy: ``tune`` (changes accepted from connections with ``secret``) and the
    allowed ``origins`` besides the Foxglove app's."""

    tune: bool = False
    origins: tuple[str, ...] = ()
    secret: str = field(default_factory=lambda: secrets.token_urlsafe(24))

    @property
    def allowed(self) -> tuple[str, ...]:
        return FOXGLOVE_ORIGINS + self.origins

    def query(self) -> str:
        """What the printed URL adds: the secret of a run that accepts changes."""
        return f"/?{SECRET_PARAMETER}={self.secret}" if self.tune else ""

    def admit(self, target: str, headers: list[tuple[str, str]]) -> tuple[str, bool]:
        """(refusal, may_tune) for a handshake's request target and headers: a refusal in words
        ('' when admitted), and whether the connection may change parameters."""
        origins = [value for name, value in headers if name.lower() == "origin"]
        if len(origins) > 1:
            return "more than one Origin header", False
        if origins:
            origin = normal_origin(origins[0])
            if origin not in self.allowed:
                return (
                    f"origin {origins[0].strip()!r} may not connect (allowed: {', '.join(self.allowed)}; "
                    f"frictwin run --live-origin adds one)"
                ), False
        given = parse_qs(urlsplit(target).query).get(SECRET_PARAMETER)
        if not given:
            return "", False
        if not self.tune:
            return "", False  # a read-only run: a secret changes nothing
        if len(given) == 1 and hmac.compare_digest(given[0].encode(), self.secret.encode()):
            return "", True
        return "wrong secret (use the URL the run printed)", False
