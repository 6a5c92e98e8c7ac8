"""Hostile clients of the live view (issue 28): nobody changes a run who was not given the URL
it printed, and no web page connects at all.

Real runs (``frictwin run --live``) and real clients: the ``websockets`` package, and a bare
socket client (``RawClient``) for a client running as another user (a child process that set
its uid to 65534) and for malformed handshakes. A read-only run refuses every change; a run
with ``--live-tune`` takes changes only from connections that presented its secret; a browser's
Origin other than the Foxglove app's (or ``--live-origin``) is refused at the handshake; the
SDK's own loopback port, which other users can find, gives no way around that.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from orchestrator.errors import UserError
from orchestrator.live.access import FOXGLOVE_ORIGINS, Access, check_origins
from orchestrator.live.relay import BROWSER_REFUSED, HEAD_LIMIT, MARK, MAX_CONNECTIONS
from orchestrator.logs.reader import read_log
from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.live.test_live import PROTOCOLS, Client
from tests.support.hostile import frictwin, one_line

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
NOBODY = 65534
IN_EFFECT = {"controller.kp": 1600.0, "controller.kv": 1100.0, "reference.omega": 7.0}  # T2's
REFUSED = 2  # the status level of a refusal (error)


# -- the handshake's checks, one by one ----------------------------------------------------------

SECRET = "s3cret"
TUNE = Access(tune=True, origins=("https://my.example",), secret=SECRET)
READ_ONLY = Access(tune=False, secret=SECRET)
ADMIT = [
    # (policy, request target, Origin header or None, refusal (a piece; "" = admitted), may tune)
    (READ_ONLY, "/", None, "", False),
    (READ_ONLY, f"/?secret={SECRET}", None, "", False),
    (READ_ONLY, "/", "https://evil.example", "origin 'https://evil.example' may not connect", False),
    (READ_ONLY, "/", "https://app.foxglove.dev", "", False),
    (READ_ONLY, "/", "HTTPS://APP.FOXGLOVE.DEV/", "", False),
    (READ_ONLY, "/", "file://", "", False),
    (READ_ONLY, "/", "null", "origin 'null' may not connect", False),
    (READ_ONLY, "/", "http://app.foxglove.dev", "may not connect", False),
    (READ_ONLY, "/", "https://app.foxglove.dev.evil.example", "may not connect", False),
    (READ_ONLY, "/", "https://app.foxglove.dev:444", "may not connect", False),
    (READ_ONLY, "/", "http://127.0.0.1:8765", "may not connect", False),
    (READ_ONLY, "/", "", "may not connect", False),
    (TUNE, "/", None, "", False),
    (TUNE, f"/?secret={SECRET}", None, "", True),
    (TUNE, f"/anything?secret={SECRET}&x=1", None, "", True),
    (TUNE, "/?secret=guess", None, "wrong secret", False),
    (TUNE, f"/?secret={SECRET}x", None, "wrong secret", False),
    (TUNE, f"/?secret={SECRET}&secret={SECRET}", None, "wrong secret", False),
    (TUNE, "/?secret=", None, "", False),
    (TUNE, f"/?secret={SECRET}", "https://app.foxglove.dev", "", True),
    (TUNE, f"/?secret={SECRET}", "https://my.example", "", True),
    (TUNE, f"/?secret={SECRET}", "https://evil.example", "may not connect", False),
    (TUNE, f"/?secret={SECRET.upper()}", None, "wrong secret", False),
    (TUNE, f"/#secret={SECRET}", None, "", False),  # a fragment is no query: watch
    (TUNE, f"/?Secret={SECRET}", None, "", False),
    (TUNE, f"/?secret={SECRET};x=1", None, "wrong secret", False),
    (TUNE, f"/?secret=%73{SECRET[1:]}", None, "", True),  # percent-escaped, the same secret
    (READ_ONLY, f"/?secret={SECRET}x", None, "", False),  # read-only: a secret changes nothing
    (READ_ONLY, "/", "https://app.foxglove.dev@evil.example", "may not connect", False),
    (READ_ONLY, "/", "file://evil.example", "may not connect", False),
    (READ_ONLY, "/", "https://studio.foxglove.dev", "", False),
    (READ_ONLY, "/", "chrome-extension://abcdefghijklmnop", "may not connect", False),
    (READ_ONLY, "/", "http://localhost:8765", "may not connect", False),
    (READ_ONLY, "/", "https://127.0.0.1", "may not connect", False),
    (READ_ONLY, "/", "https://xn--pp-foxglove-dev.example", "may not connect", False),
    (TUNE, f"/?secret={SECRET}", "https://my.example:443", "may not connect", False),
    (TUNE, f"/?secret={SECRET}", "http://my.example", "may not connect", False),
]


@pytest.mark.parametrize(("access", "target", "origin", "refusal", "tune"), ADMIT)
def test_the_handshake_checks(access, target, origin, refusal, tune):
    headers = [("Host", "127.0.0.1:8765")] + ([("Origin", origin)] if origin is not None else [])
    said, may_tune = access.admit(target, headers)
    assert (refusal in said if refusal else said == "") and may_tune == tune, said


def test_two_origin_headers_are_refused():
    said, tune = TUNE.admit(f"/?secret={SECRET}", [("Origin", "https://app.foxglove.dev"), ("origin", "https://x.y")])
    assert said == "more than one Origin header" and not tune


@pytest.mark.parametrize("value", ["evil", "https://", "https://a b", "ws://x/y", "javascript:alert(1)"])
def test_a_bad_live_origin_is_refused(value):
    with pytest.raises(UserError, match=re.escape(f"--live-origin {value}: expected an origin")):
        check_origins([value])


def test_every_secret_is_new_and_long():
    secrets = {Access(tune=True).secret for _ in range(100)}
    assert len(secrets) == 100 and min(len(s) for s in secrets) >= 32
    assert FOXGLOVE_ORIGINS[0] == "https://app.foxglove.dev"


# -- a bare client, for another user and malformed handshakes -----------------------------------


class RawClient:
    """A Foxglove WebSocket client on a bare socket (nothing to import after a fork)."""

    def __init__(self, port: int, target: str = "/", origin: str | None = None, timeout: float = 10.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        head = (
            f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n"
            + (f"Origin: {origin}\r\n" if origin else "")
            + "\r\n"
        )
        self.sock.sendall(head.encode())
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = self.sock.recv(4096)
            if not chunk:
                break
            data += chunk
        answer, _, self.buffer = data.partition(b"\r\n\r\n")
        self.status = int(answer.split(b" ", 2)[1]) if answer else 0
        self.body = self.buffer.decode(errors="replace")

    def send(self, **message) -> None:
        data = json.dumps(message).encode()
        mask = os.urandom(4)
        size = bytes([0x80 | len(data)]) if len(data) < 126 else bytes([0x80 | 126]) + struct.pack(">H", len(data))
        self.sock.sendall(b"\x81" + size + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _exactly(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def messages(self, until) -> list[dict]:
        """The JSON messages received until ``until(message)`` is true or the socket times out."""
        got = []
        try:
            while True:
                b0, b1 = self._exactly(2)
                n = b1 & 0x7F
                if n == 126:
                    n = struct.unpack(">H", self._exactly(2))[0]
                elif n == 127:
                    n = struct.unpack(">Q", self._exactly(8))[0]
                payload = self._exactly(n)
                if b0 & 0x0F == 8:
                    break
                if b0 & 0x0F == 1:
                    got.append(json.loads(payload))
                    if until(got[-1]):
                        break
        except (TimeoutError, ConnectionError, OSError):
            pass
        return got

    def refused(self, name: str) -> list[str]:
        """Set ``name`` to 1.5; the refusals received that name it."""
        self.send(op="setParameters", parameters=[{"name": name, "value": 1.5}], id=name)
        said = self.messages(lambda m: m.get("op") == "status" and name in m.get("message", ""))
        return [m["message"] for m in said if m.get("op") == "status" and name in m["message"]]

    def close(self) -> None:
        self.sock.close()


def listening_ports(pid: int) -> set[int]:
    """The TCP ports process ``pid`` listens on (its sockets' inodes in /proc/net/tcp*)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


def as_nobody(job) -> dict:
    """``job()`` in a child process running as uid/gid 65534 (skipped unless root); its result."""
    if os.getuid() != 0:
        pytest.skip("switching to another user needs root")
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: another user from here on
        try:
            os.close(read)
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            result = {"uid": os.getuid(), **job()}
        except BaseException as exc:  # noqa: BLE001 - reported to the parent
            result = {"error": repr(exc)}
        os.write(write, json.dumps(result).encode())
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as f:
        data = f.read()
    os.waitpid(pid, 0)
    return json.loads(data)


# -- real runs -----------------------------------------------------------------------------------


def start(tmp_path: Path, *more: str) -> tuple[subprocess.Popen, str, Path]:
    """T2 recording kp, kv and omega, paced, served live: (process, printed URL, log)."""
    scenario = tmp_path / "t2.toml"
    scenario.write_text(
        T2.read_text() + '\n[record]\nplant = ["x1"]\ncontroller = ["u", "kp", "kv"]\nreference = ["xd", "omega"]\n'
    )
    out = tmp_path / "live.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", str(scenario), "--stop-time", "60", "--realtime", "1"]
        + ["--live", "127.0.0.1:0", *more, "-o", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = proc.stdout.readline()
    assert line.startswith("live view: ws://"), line + proc.stderr.read()
    return proc, line.split()[2], out


def stop(proc: subprocess.Popen) -> tuple[int, str, str]:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


async def refused_at_handshake(url: str, origin: str | None = None) -> tuple[int, str]:
    headers = {"Origin": origin} if origin else {}
    with pytest.raises(InvalidStatus) as info:
        await connect(url, subprotocols=PROTOCOLS, additional_headers=headers)
    return info.value.response.status_code, bytes(info.value.response.body).decode()


async def set_and_hear(client: Client, name: str, value: float) -> tuple[list[str], list[float]]:
    """Set ``name``: (the refusals naming it, the values the reply gives it)."""
    await client.send(op="setParameters", parameters=[{"name": name, "value": value}], id=name)
    await client.until(lambda: any(m.get("id") == name for m in client.ops.get("parameterValues", [])))
    await asyncio.sleep(0.2)  # a refusal's status follows the reply
    while True:
        try:
            await asyncio.wait_for(client.pump(0.2), 0.3)
        except TimeoutError:
            break
    said = [m["message"] for m in client.ops.get("status", []) if m["level"] == REFUSED and f"{name}:" in m["message"]]
    values = [p["value"] for m in client.ops["parameterValues"] if m.get("id") == name for p in m["parameters"]]
    return said, values


def test_a_read_only_run_refuses_every_change_and_every_web_page(tmp_path):
    """Without --live-tune: a native client, the Foxglove app and a client holding a secret all
    watch, and every change they ask for is refused with a message; a browser page of another
    origin, Origin: null, an oversized handshake and a connection beyond the limit are refused
    at the handshake. The log has no change; kp, kv and omega never moved."""
    proc, url, out = start(tmp_path)
    try:
        assert "?secret=" not in url and SECRET not in url
        port = urlsplit(url).port

        async def clients():
            native = await Client.open(url)
            app = Client(await connect(url, subprotocols=PROTOCOLS, additional_headers={"Origin": FOXGLOVE_ORIGINS[0]}))
            keyed = await Client.open(url + "/?secret=guess")
            await native.until(lambda: "/controller" in native.channels())
            said = {
                "controller.kp": await set_and_hear(native, "controller.kp", 2500.0),
                "controller.kv": await set_and_hear(app, "controller.kv", 10.0),
                "reference.omega": await set_and_hear(keyed, "reference.omega", 9.0),
            }
            evil = await refused_at_handshake(url, "https://evil.example")
            null = await refused_at_handshake(url, "null")
            return said, evil, null

        said, evil, null = asyncio.run(clients())
        big = RawClient(port, "/?" + "x" * (HEAD_LIMIT + 10))
        crowd = [socket.create_connection(("127.0.0.1", port)) for _ in range(MAX_CONNECTIONS + 1)]
        late = RawClient(port)
        for s in crowd:
            s.close()
    finally:
        code, stdout, stderr = stop(proc)
    for name, (refusals, values) in said.items():
        assert (
            refusals and "this run's live view is read-only (frictwin run --live-tune accepts changes)" in refusals[0]
        )
        assert values == [IN_EFFECT[name]], (name, values)  # the reply: the value in effect, unchanged
    assert evil[0] == 403 and "origin 'https://evil.example' may not connect" in evil[1]
    assert null[0] == 403 and "origin 'null' may not connect" in null[1]
    assert big.status == 431 and late.status == 503, (big.status, late.status)
    assert code == 130, stderr
    assert "frictwin: note: live view: refused" in stderr
    log = read_log(out)
    assert "/frictwin/events" not in log.topics
    for name, value in IN_EFFECT.items():
        assert set(log.signal(name)[1].tolist()) == {value}, name


def test_a_tuned_run_takes_changes_only_from_its_url(tmp_path):
    """With --live-tune: the URL's secret lets the Foxglove app and a native client change kp
    and kv; a client without it is refused with a message, one with a wrong secret or a foreign
    origin at the handshake. A client running as another user is refused both through the run's
    address and through the SDK server's own port (found in /proc/net/tcp, as any user can), and
    the secret is not in the run's command line. The log holds exactly the two changes."""
    proc, url, out = start(tmp_path, "--live-tune", "--live-origin", "https://my.example")
    try:
        parts = urlsplit(url)
        secret = parts.query.split("=", 1)[1]
        assert parts.query.startswith("secret=") and len(secret) >= 32
        front = parts.port
        inner = listening_ports(proc.pid) - {front}
        assert len(inner) == 1, inner
        (inner,) = inner
        assert inner in BROWSER_REFUSED, f"the SDK's port {inner} is one browsers reach"
        base = f"ws://127.0.0.1:{front}"

        def other_user() -> dict:
            cmdline = Path(f"/proc/{proc.pid}/cmdline").read_bytes().decode()
            try:
                Path(f"/proc/{proc.pid}/environ").read_bytes()
                environ = "readable"
            except PermissionError:
                environ = "refused"
            via_front = RawClient(front)
            via_inner = RawClient(inner)
            guessed = RawClient(front, "/?secret=" + "A" * len(secret))
            return {
                "secret_in_cmdline": secret in cmdline,
                "environ": environ,
                "front": [via_front.status, via_front.refused("controller.kp")],
                "inner": [via_inner.status, via_inner.refused("controller.kv")],
                "guessed": [guessed.status, guessed.body],
            }

        nobody = as_nobody(other_user)

        async def clients():
            app = Client(await connect(url, subprotocols=PROTOCOLS, additional_headers={"Origin": FOXGLOVE_ORIGINS[0]}))
            native = await Client.open(url)
            mine = Client(
                await connect(url, subprotocols=PROTOCOLS, additional_headers={"Origin": "https://my.example"})
            )
            stranger = await Client.open(base)
            await app.until(lambda: "/controller" in app.channels())
            said = {
                "app": await set_and_hear(app, "controller.kp", 2500.0),
                "native": await set_and_hear(native, "controller.kv", 40.0),
                "stranger": await set_and_hear(stranger, "reference.omega", 9.0),
            }
            await mine.until(lambda: "serverInfo" in mine.ops)
            wrong = await refused_at_handshake(base + "/?secret=" + secret[:-1] + "x")
            evil = await refused_at_handshake(url, "https://evil.example")
            await asyncio.sleep(0.5)  # the changes take effect at the next communication point
            return said, wrong, evil

        said, wrong, evil = asyncio.run(clients())
    finally:
        code, stdout, stderr = stop(proc)
    assert "error" not in nobody, nobody
    assert nobody["uid"] == NOBODY and not nobody["secret_in_cmdline"] and nobody["environ"] == "refused"
    need = "changes need the run's secret (connect with the URL the run printed)"
    assert nobody["front"][0] == 101 and need in nobody["front"][1][0], nobody
    assert nobody["inner"][0] == 101 and need in nobody["inner"][1][0], nobody
    assert nobody["guessed"][0] == 403 and "wrong secret" in nobody["guessed"][1], nobody
    assert said["app"] == ([], [2500.0]) and said["native"] == ([], [40.0]), said
    assert need in said["stranger"][0][0] and said["stranger"][1] == [7.0], said
    assert wrong[0] == 403 and "wrong secret (use the URL the run printed)" in wrong[1]
    assert evil[0] == 403 and "may not connect" in evil[1]
    assert code == 130, stderr
    log = read_log(out)
    events = log.topics["/frictwin/events"]
    assert sorted(zip(events["name"], events["new"], strict=True)) == [
        ("controller.kp", 2500.0),
        ("controller.kv", 40.0),
    ]
    assert set(log.signal("reference.omega")[1].tolist()) == {7.0}
    assert set(log.signal("controller.kp")[1].tolist()) == {1600.0, 2500.0}


def raw(port: int, data: bytes) -> bytes:
    """What the run answers to ``data`` sent on a fresh connection (until it closes it)."""
    with socket.create_connection(("127.0.0.1", port), timeout=15) as sock:
        sock.sendall(data)
        answer = b""
        try:
            while chunk := sock.recv(4096):
                answer += chunk
        except (TimeoutError, ConnectionResetError):
            pass
    return answer


MALFORMED = {
    "a TLS hello": (b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03" + b"\0" * 32 + b"\r\n\r\n", b"400"),
    "a POST": (b"POST / HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\n\r\n", b"400"),
    "HTTP/2's preface": (b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n", b"400"),
    "a header without a colon": (b"GET / HTTP/1.1\r\nHost x\r\n\r\n", b"400"),
    "a bare request line": (b"GET /\r\n\r\n", b"400"),
    "HTTP/0.9 junk": (b"\x00\xff" * 100 + b"\r\n\r\n", b"400"),
    "an evil Origin on a plain GET": (b"GET / HTTP/1.1\r\nHost: x\r\nOrigin: https://evil.example\r\n\r\n", b"403"),
}


@pytest.mark.slow
def test_malformed_handshakes_and_forged_marks_change_nothing(tmp_path):
    """A --live-tune run: each malformed handshake gets its HTTP status and the run goes on; a
    client without the secret that sends the relay's mark itself (a guessed token, through the
    run's port and through the SDK's own) is refused its changes; the holder of the URL still
    changes kp. The log holds that change only."""
    proc, url, out = start(tmp_path, "--live-tune")
    try:
        front = urlsplit(url).port
        (inner,) = listening_ports(proc.pid) - {front}
        answers = {name: raw(front, data) for name, (data, _) in MALFORMED.items()}
        forged = {}
        for name, port in (("front", front), ("inner", inner)):
            client = RawClient(port)
            client.send(op="setParameters", parameters=[{"name": MARK, "value": "A" * 32}], id=MARK)
            forged[name] = client.refused("controller.kv")
            client.close()

        async def owner():
            me = await Client.open(url)
            await me.until(lambda: "/controller" in me.channels())
            said = await set_and_hear(me, "controller.kp", 2500.0)
            await asyncio.sleep(0.5)
            return said

        said = asyncio.run(owner())
    finally:
        code, stdout, stderr = stop(proc)
    for name, (_, status) in MALFORMED.items():
        assert answers[name].startswith(b"HTTP/1.1 " + status), (name, answers[name][:80])
    need = "changes need the run's secret"
    assert need in forged["front"][0] and need in forged["inner"][0], forged
    assert said == ([], [2500.0]), said
    assert code == 130, stderr
    events = read_log(out).topics["/frictwin/events"]
    assert list(zip(events["name"], events["new"], strict=True)) == [("controller.kp", 2500.0)]


def test_an_address_reachable_from_the_network_is_said_in_one_line(tmp_path):
    r = frictwin("run", T2, "--stop-time", "0.05", "--live", "0.0.0.0:0", "--live-tune", "-o", tmp_path / "x.mcap")
    assert r.returncode == 0, r.stderr
    [warning] = [line for line in r.stderr.splitlines() if "warning" in line]
    assert warning.startswith("frictwin: warning: --live 0.0.0.0:") and warning.endswith(
        "is reachable from the network: anyone who can connect to it watches the run; changes need the URL's "
        "secret, which travels unencrypted"
    )
    r = frictwin("run", T2, "--stop-time", "0.05", "--live", "localhost:0", "-o", tmp_path / "y.mcap")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--live-tune"], "--live-tune: only with --live"),
        (["--live-origin", "https://x.y"], "--live-origin: only with --live"),
        (["--live", "127.0.0.1:0", "--live-origin", "evil"], "--live-origin evil: expected an origin"),
    ],
)
def test_bad_live_options_are_one_line(tmp_path, args, says):
    from tests.support.hostile import in_process

    code, _, err = in_process("run", T2, "--stop-time", "0.05", "-o", tmp_path / "x.mcap", *args)
    one_line(code, err, 2, says)
    assert not list(tmp_path.iterdir())
