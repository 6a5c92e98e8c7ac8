"""The live view of ``frictwin run --live``: a real Foxglove WebSocket server (foxglove-sdk), a
real WebSocket client (the ``websockets`` package) speaking the Foxglove WebSocket protocol.

The client offers the subprotocols ``foxglove.websocket.v1`` and ``foxglove.sdk.v1`` (the
Foxglove app offers both): foxglove-sdk 0.30 accepts only ``foxglove.sdk.v1``, its new name for
the same protocol (same JSON and binary messages), and the handshake settles on it.
"""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import struct
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from orchestrator.logs.reader import read_log
from orchestrator.paths import ROOT, SCENARIO_DIR

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
PROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 1  # binary opcode of a server message: opcode, subscription id (u32), log time (u64), payload


class Client:
    """A Foxglove WebSocket client: JSON ops kept by op, binary messages by subscription."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.ops: dict[str, list[dict]] = {}
        self.data: dict[int, list[tuple[int, bytes]]] = {}
        self.closed = False

    @classmethod
    async def open(cls, url: str) -> Client:
        return cls(await connect(url, subprotocols=PROTOCOLS, max_size=None))

    async def pump(self, timeout: float = 10.0) -> bool:
        """Receive one message; False once the server has closed the connection."""
        try:
            message = await asyncio.wait_for(self.ws.recv(), timeout)
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(message, bytes):
            op, sub, log_time = struct.unpack_from("<BIQ", message)
            assert op == MESSAGE_DATA, op
            self.data.setdefault(sub, []).append((log_time, message[13:]))
        else:
            m = json.loads(message)
            self.ops.setdefault(m["op"], []).append(m)
        return True

    async def until(self, done, timeout: float = 20.0) -> None:
        """Pump until ``done()`` is true (AssertionError if the connection closes first)."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while not done():
            assert await self.pump(max(0.01, end - loop.time())), "the server closed the connection"

    async def drain(self, timeout: float = 60.0) -> None:
        """Pump until the server closes the connection."""
        while await self.pump(timeout):
            pass

    async def send(self, **message) -> None:
        await self.ws.send(json.dumps(message))

    def channels(self) -> dict[str, dict]:
        return {c["topic"]: c for m in self.ops.get("advertise", []) for c in m["channels"]}

    async def subscribe(self, topics: list[str]) -> dict[str, int]:
        """Subscribe (subscription id = channel id); topic -> subscription id."""
        chans = self.channels()
        subs = {t: chans[t]["id"] for t in topics}
        await self.send(op="subscribe", subscriptions=[{"id": i, "channelId": i} for i in subs.values()])
        return subs


async def start(*args: str) -> tuple[asyncio.subprocess.Process, str]:
    """``frictwin run ...`` as a process; (process, the live view's URL it printed)."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "orchestrator",
        "run",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        cwd=ROOT,
    )
    line = (await asyncio.wait_for(proc.stdout.readline(), 60)).decode()
    assert line.startswith("live view: ws://"), line + (await proc.stderr.read()).decode()
    return proc, line.split()[2]


async def finish(proc: asyncio.subprocess.Process) -> tuple[int, str, str]:
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    return proc.returncode, out.decode(), err.decode()


def log_messages(path: Path) -> dict[str, dict[int, bytes]]:
    """topic -> log time -> message of a log."""
    out: dict[str, dict[int, bytes]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, {})[message.log_time] = message.data
    return out


def log_schemas(path: Path) -> dict[str, tuple[str, str]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {
        c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].data.decode())
        for c in summary.channels.values()
    }


async def watch_plant(*args: str) -> tuple[Client, dict[str, int], tuple[int, str, str]]:
    """``frictwin run ARGS`` watched live to its end: subscribed to /plant once advertised;
    (client, subscriptions, (exit code, stdout, stderr))."""
    proc, url = await start(*args)
    client = await Client.open(url)
    await client.until(lambda: "/plant" in client.channels())
    subs = await client.subscribe(["/plant"])
    await client.drain()
    return client, subs, await finish(proc)


def test_live_view_serves_the_logs_channels_and_messages(tmp_path: Path) -> None:
    """Connects, sees every channel of the log advertised with the log's schema, subscribes to
    /plant and receives, from its first message to the end of the run, exactly the log's
    messages (same log times, same bytes): a paced run sends every communication point."""
    out = tmp_path / "t2.mcap"

    client, subs, (rc, stdout, stderr) = asyncio.run(
        watch_plant(str(T2), "--stop-time", "3", "--realtime", "1", "--live", "127.0.0.1:0", "-o", str(out))
    )
    assert client.ws.subprotocol == "foxglove.sdk.v1"
    assert rc == 0, stderr
    assert client.ops["serverInfo"][0]["name"] == "frictwin"
    schemas = log_schemas(out)
    channels = client.channels()
    assert "/frictwin/events" not in schemas, "nothing changed: the log has the topics of any run"
    assert set(channels) == set(schemas) | {"/frictwin/events"}
    for topic, (name, data) in schemas.items():
        c = channels[topic]
        assert (c["encoding"], c["schemaEncoding"], c["schemaName"], c["schema"]) == ("json", "jsonschema", name, data)
    got = client.data[subs["/plant"]]
    plant = log_messages(out)["/plant"]
    times = sorted(plant)
    first = times.index(got[0][0])
    assert [t for t, _ in got] == times[first:], "every communication point from the first one received"
    assert len(got) > 2000, f"only {len(got)} of {len(times)} points received"
    assert all(payload == plant[t] for t, payload in got)
    assert stdout.splitlines()[-1].startswith("realtime 1x: achieved"), stdout


def kp_scenario(tmp_path: Path) -> Path:
    """T2 recording the control and the gain kp itself, so the log shows when kp changed."""
    path = tmp_path / "t2-kp.toml"
    path.write_text(T2.read_text() + '\n[record]\nplant = ["x1", "x2"]\ncontroller = ["u", "kp"]\n')
    return path


def test_set_kp_mid_run_takes_effect_at_the_next_step(tmp_path: Path) -> None:
    """With --live-tune, the client of the URL the run printed reads the parameters, sets
    controller.kp once the run has passed t = 1 s, and
    asks for a fixed parameter and an unknown one: both refused with an error status, the run goes
    on. The log's /frictwin/events holds the change at the step after the one during which it was
    received; kp in the log changes exactly there, and the trajectory equals the unchanged run's
    up to that point and differs from there on."""
    scenario, out, ref = kp_scenario(tmp_path), tmp_path / "live.mcap", tmp_path / "ref.mcap"

    async def body():
        proc, url = await start(
            str(scenario),
            "--stop-time",
            "2.5",
            "--realtime",
            "1",
            "--live",
            "127.0.0.1:0",
            "--live-tune",
            "-o",
            str(out),
        )
        client = await Client.open(url)
        await client.until(lambda: "/controller" in client.channels())
        await client.send(op="getParameters", parameterNames=[], id="all")
        await client.until(lambda: any(m.get("id") == "all" for m in client.ops.get("parameterValues", [])))
        (reply,) = [m for m in client.ops["parameterValues"] if m.get("id") == "all"]
        listed = {p["name"]: p["value"] for p in reply["parameters"]}
        await client.send(op="subscribeParameterUpdates", parameterNames=["controller.kp"])
        sub = (await client.subscribe(["/controller"]))["/controller"]
        await client.until(lambda: any(json.loads(m)["t"] >= 1.0 for _, m in client.data.get(sub, [])[-5:]))
        seen = max(t for t, _ in client.data[sub])
        await client.send(op="setParameters", parameters=[{"name": "controller.kp", "value": 2500}], id="kp")
        await client.send(
            op="setParameters",
            parameters=[{"name": "observer.x2_hat_start", "value": 1.0}, {"name": "controller.nope", "value": 1.0}],
            id="bad",
        )
        await client.drain()
        return client, listed, seen, await finish(proc)

    client, listed, seen_ns, (rc, stdout, stderr) = asyncio.run(body())
    assert rc == 0, stderr
    assert listed["controller.kp"] == 1600.0 and listed["plant.vartheta"] == 330.0
    assert "observer.x2_hat_start" not in listed, "fixed parameters are not offered"
    refusals = [m["message"] for m in client.ops.get("status", []) if m["level"] == 2]
    assert any("observer.x2_hat_start is a fixed parameter" in m for m in refusals), refusals
    assert any("controller.nope: no such parameter" in m for m in refusals), refusals
    updates = [p for m in client.ops["parameterValues"] for p in m["parameters"] if p["name"] == "controller.kp"]
    assert updates[-1]["value"] == 2500.0, updates

    events = log_messages(out)["/frictwin/events"]
    assert len(events) == 1
    ((t_ns, raw),) = events.items()
    event = json.loads(raw)
    assert (event["name"], event["old"], event["new"]) == ("controller.kp", 1600.0, 2500.0)
    assert t_ns == round(event["t"] * 1e9) and t_ns > seen_ns, "applied after the client saw t >= 1 s"
    assert round((event["t"] - event["received_t"]) * 1e9) == 1_000_000, "the step after it was received"

    from orchestrator.cli import main  # the reference: the same run at full speed, kp unchanged

    assert main(["run", str(scenario), "--stop-time", "2.5", "-o", str(ref)]) == 0
    live, same = read_log(out), read_log(ref)
    t, kp = live.signal("controller.kp")
    k = int((t == t_ns).nonzero()[0][0])
    assert (kp[:k] == 1600.0).all() and (kp[k:] == 2500.0).all()
    for name, changes_at in (("controller.u", k), ("plant.x1", k + 1)):
        a, b = live.signal(name)[1], same.signal(name)[1]
        assert (a[:changes_at] == b[:changes_at]).all(), name
        assert a[changes_at] != b[changes_at], name


def test_ctrl_c_during_a_live_realtime_run(tmp_path: Path) -> None:
    """SIGINT while a client watches: the log is finished as for any interrupted run (exit
    130, status interrupted), the server closes the client's connection and stops listening."""
    out = tmp_path / "t2.mcap"

    async def body():
        proc, url = await start(
            str(T2), "--stop-time", "30", "--realtime", "1", "--live", "127.0.0.1:0", "-o", str(out)
        )
        client = await Client.open(url)
        await client.until(lambda: "/plant" in client.channels())
        sub = (await client.subscribe(["/plant"]))["/plant"]
        await client.until(lambda: len(client.data.get(sub, [])) > 200)
        proc.send_signal(signal.SIGINT)
        await client.drain(timeout=10)
        result = await finish(proc)
        try:
            await Client.open(url)
            listening = True
        except OSError:
            listening = False
        return client, listening, result

    client, listening, (rc, stdout, stderr) = asyncio.run(body())
    assert rc == 130, stderr
    assert client.closed and not listening
    log = read_log(out)
    assert log.status == "interrupted"
    assert 0.2 < log.signal("plant.x1")[0][-1] / 1e9 < 30
    assert stdout.splitlines()[-1].startswith("realtime 1x: achieved"), stdout


def test_full_speed_live_view_decimates_and_says_so(tmp_path: Path) -> None:
    """Without --realtime the run goes at full speed; a subscribed client gets evenly spread
    communication points, each equal to the log's, and the run's note says how many."""
    out = tmp_path / "t2.mcap"

    async def body():
        proc, url = await start(str(T2), "--live", "127.0.0.1:0", "-o", str(out))
        client = await Client.open(url)
        await client.until(lambda: "/frictwin/events" in client.channels())
        subs = await client.subscribe(list(client.channels()))
        await client.drain()
        return client, subs, await finish(proc)

    client, subs, (rc, stdout, stderr) = asyncio.run(body())
    assert rc == 0, stderr
    logged = log_messages(out)
    got = {topic: client.data.get(sub, []) for topic, sub in subs.items()}
    assert got["/plant"], "some messages arrive while the run goes on"
    for topic, messages in got.items():
        assert all(payload == logged[topic][t] for t, payload in messages), topic
    assert len(got["/plant"]) < len(logged["/plant"]) / 2
    assert "live view: " in stderr and "communication points sent to subscribers" in stderr


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--realtime", "0"], "--realtime 0: the factor must be > 0"),
        (["--realtime", "-2"], "--realtime -2: the factor must be > 0"),
        (["--realtime", "nan"], "--realtime nan: the factor must be > 0"),
        (["--live", "99999"], "--live 99999: expected [HOST:]PORT"),
        (["--live", "localhost:http"], "--live localhost:http: expected [HOST:]PORT"),
    ],
)
def test_bad_options_are_one_line(tmp_path: Path, args: list[str], says: str) -> None:
    from tests.test_cli import frictwin

    r = frictwin("run", T2, "--stop-time", "0.1", "-o", tmp_path / "x.mcap", *args)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert says in r.stderr, r.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_a_port_in_use_is_one_line(tmp_path: Path) -> None:
    from tests.test_cli import frictwin

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = frictwin("run", T2, "--stop-time", "0.1", "-o", tmp_path / "x.mcap", "--live", f"127.0.0.1:{port}")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert f"--live 127.0.0.1:{port}: cannot serve the live view" in r.stderr


def test_default_address(tmp_path: Path) -> None:
    """--live alone serves at 127.0.0.1:8765 (skipped when that port is taken on this machine)."""
    with socket.socket() as probe:
        if probe.connect_ex(("127.0.0.1", 8765)) == 0:
            pytest.skip("port 8765 is in use on this machine")
    from tests.test_cli import frictwin

    r = frictwin("run", T2, "--stop-time", "0.2", "-o", tmp_path / "x.mcap", "--live")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith("live view: ws://127.0.0.1:8765 "), r.stdout
