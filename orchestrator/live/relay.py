"""The live view's front door: frictwin's own listener at the run's address checks each WebSocket
handshake (``access.Access``) and relays the connections it admits, byte for byte, to the
foxglove-sdk server, which has no handshake hooks of its own and listens on loopback only.

That server's port is one browsers refuse to connect to (``BROWSER_REFUSED``, the Fetch
standard's "bad ports"), so no web page reaches it around the checks. A connection that may
change parameters is marked by a first message the relay sends for it, holding a token that
never leaves this process (``ParameterBridge`` accepts changes from marked connections only).
"""

from __future__ import annotations

import json
import os
import socket
import threading
from collections.abc import Callable

from orchestrator.live.access import Access

HEAD_LIMIT = 16 << 10  # bytes of a handshake's request head, at most
HANDSHAKE_TIMEOUT = 10.0  # seconds a client has to send its handshake
MAX_CONNECTIONS = 32  # relayed at once; more are refused (503)
#: loopback ports for the SDK's server that browsers refuse (the unprivileged Fetch "bad ports")
BROWSER_REFUSED = (1719, 1720, 1723, 2049, 3659, 4045, 4190, 5060, 5061, 6000, 6566, 6665, 6666, 6667, 6668, 6669)
MARK = "frictwin.relay"  # the parameter name of the relay's mark


def mark_frame(token: str) -> bytes:
    """The relay's mark: a masked text frame, as a client sends it, setting ``MARK`` to ``token``."""
    payload = json.dumps({"op": "setParameters", "parameters": [{"name": MARK, "value": token}], "id": MARK})
    data = payload.encode()
    mask = os.urandom(4)
    size = bytes([0x80 | len(data)]) if len(data) < 126 else bytes([0x80 | 126]) + len(data).to_bytes(2, "big")
    return bytes([0x81]) + size + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data))


class _Refused(Exception):
    def __init__(self, status: str, reason: str) -> None:
        super().__init__(reason)
        self.status = status


def _read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """(the HTTP head up to its blank line, the bytes after it)."""
    data = b""
    while b"\r\n\r\n" not in data and len(data) <= HEAD_LIMIT:
        chunk = sock.recv(4096)
        if not chunk:
            raise _Refused("", "closed during the handshake")
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    if len(head) > HEAD_LIMIT:
        raise _Refused("431 Request Header Fields Too Large", f"a handshake longer than {HEAD_LIMIT} bytes")
    return head + b"\r\n\r\n", rest


def _request(head: bytes) -> tuple[str, list[tuple[str, str]]]:
    """(request target, headers) of a GET request's head."""
    try:
        line, *fields = head.decode("latin-1").split("\r\n")
        method, target, version = line.split(" ")
    except ValueError:
        raise _Refused("400 Bad Request", "not an HTTP request") from None
    if method != "GET" or not version.startswith("HTTP/1."):
        raise _Refused("400 Bad Request", "not a WebSocket handshake (GET ... HTTP/1.1)")
    headers = []
    for text in fields:
        if text:
            name, colon, value = text.partition(":")
            if not colon:
                raise _Refused("400 Bad Request", "a malformed header line")
            headers.append((name.strip(), value.strip()))
    return target, headers


def _pump(src: socket.socket, dst: socket.socket) -> None:
    """Copy from ``src`` to ``dst`` until either side closes; then close both directions."""
    buffer = bytearray(1 << 16)
    view = memoryview(buffer)
    try:
        while n := src.recv_into(buffer):
            dst.sendall(view[:n])
    except OSError:
        pass
    finally:
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class Relay:
    """Listens at (``host``, ``port``) from construction (``port`` 0: a free one, then ``port``
    is it; OSError if it cannot); ``serve`` starts relaying to the SDK's server; ``close`` stops."""

    def __init__(self, host: str, port: int, access: Access) -> None:
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
        self.sock = socket.socket(family, kind, proto)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(address)
            self.sock.listen(64)
        except OSError:
            self.sock.close()
            raise
        self.port = self.sock.getsockname()[1]
        self.access = access
        self.upstream = 0
        self.mark = b""
        self.lock = threading.Lock()
        self.open: set[socket.socket] = set()
        self.refused: list[str] = []  # why each refused handshake was refused
        self.closing = False

    def serve(self, upstream: int, mark: bytes, on_refused: Callable[[str], None] | None = None) -> None:
        """Relay admitted connections to 127.0.0.1:``upstream``, sending ``mark`` first for those
        that may change parameters."""
        self.upstream, self.mark, self.on_refused = upstream, mark, on_refused
        threading.Thread(target=self._accept, name="frictwin-live-relay", daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, peer = self.sock.accept()
            except OSError:
                return  # closed
            threading.Thread(target=self._handle, args=(client, peer), daemon=True).start()

    def _handle(self, client: socket.socket, peer) -> None:
        upstream = None
        with self.lock:
            if self.closing:
                client.close()
                return
            self.open.add(client)
            crowded = len(self.open) > MAX_CONNECTIONS
        try:
            client.settimeout(HANDSHAKE_TIMEOUT)
            head, rest = _read_head(client)
            if crowded:
                raise _Refused("503 Service Unavailable", f"more than {MAX_CONNECTIONS} connections at once")
            target, headers = _request(head)
            refusal, tune = self.access.admit(target, headers)
            if refusal:
                raise _Refused("403 Forbidden", refusal)
            upstream = socket.create_connection(("127.0.0.1", self.upstream), timeout=HANDSHAKE_TIMEOUT)
            with self.lock:
                self.open.add(upstream)
            line_end = head.index(b"\r\n")
            upstream.sendall(b"GET / HTTP/1.1" + head[line_end:])  # the secret stays here
            answer, more = _read_head(upstream)
            if tune and answer.startswith(b"HTTP/1.1 101"):
                upstream.sendall(self.mark)
            if rest:
                upstream.sendall(rest)
            client.sendall(answer + more)
            client.settimeout(None)
            upstream.settimeout(None)
            back = threading.Thread(target=_pump, args=(upstream, client), daemon=True)
            back.start()
            _pump(client, upstream)
            back.join()
        except _Refused as refused:
            self._refuse(client, peer, refused)
        except OSError:
            pass
        finally:
            with self.lock:
                for s in (client, upstream):
                    if s is not None:
                        self.open.discard(s)
                        s.close()

    def _refuse(self, client: socket.socket, peer, refused: _Refused) -> None:
        why = f"{peer[0]}:{peer[1]}: {refused}"
        self.refused.append(why)
        if self.on_refused is not None:
            self.on_refused(why)
        if refused.status:
            body = f"frictwin: refused: {refused}\n".encode()
            try:
                client.sendall(
                    f"HTTP/1.1 {refused.status}\r\nContent-Type: text/plain; charset=utf-8\r\n"
                    f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode()
                    + body
                )
            except OSError:
                pass

    def close(self) -> None:
        """Stop listening and end every relayed connection; never raises."""
        with self.lock:
            self.closing = True
            sockets = [self.sock, *self.open]
        for s in sockets:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self.sock.close()
