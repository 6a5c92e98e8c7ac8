"""Pacing of ``frictwin run --realtime 1``: lateness of 10 s of T2 at 1 ms (10,001 points),
recorded, without and with a live client subscribed to every topic (a real Foxglove WebSocket
client, the ``websockets`` package, in this process while the run is another).

    .venv/bin/python -m benchmarks.realtime_lateness [--stop-time 10] [--repeat 1]

Prints one row per run: lateness mean, p99 and max, points more than one step late, the achieved
factor, and the load average (the figures depend on what else the machine does).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
from pathlib import Path

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from orchestrator.logs.reader import read_log
from orchestrator.paths import ROOT, SCENARIO_DIR

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
PROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


async def _client(url: str) -> int:
    """Subscribe to every advertised channel and receive until the server closes; messages received."""
    received, subscribed = 0, set()
    async with connect(url, subprotocols=PROTOCOLS, max_size=None) as ws:
        try:
            async for message in ws:
                if isinstance(message, bytes):
                    received += 1
                    continue
                m = json.loads(message)
                if m.get("op") == "advertise":
                    new = [c["id"] for c in m["channels"] if c["id"] not in subscribed]
                    subscribed.update(new)
                    await ws.send(
                        json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": i} for i in new]})
                    )
        except ConnectionClosed:
            pass
    return received


async def _run(out: Path, stop: float, live: bool) -> int:
    args = [
        sys.executable,
        "-m",
        "orchestrator",
        "run",
        str(T2),
        "--stop-time",
        str(stop),
        "--realtime",
        "1",
        "-o",
        str(out),
    ] + (["--live", "127.0.0.1:0"] if live else [])
    proc = await asyncio.create_subprocess_exec(
        *args, cwd=ROOT, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )
    received = 0
    if live:
        line = (await proc.stdout.readline()).decode()
        if not line.startswith("live view: ws://"):
            raise SystemExit(f"no live view: {line}{(await proc.stderr.read()).decode()}")
        received = await _client(line.split()[2])
    _, err = await proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}): {err.decode()}")
    return received


def measure(stop: float, live: bool) -> dict[str, float]:
    """One paced run; its pacing figures from the log's frictwin.result."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rt.mcap"
        load = os.getloadavg()[0]
        received = asyncio.run(_run(out, stop, live))
        r = read_log(out).result
    return {
        "mean_us": float(r["lateness_mean_s"]) * 1e6,
        "p99_us": float(r["lateness_p99_s"]) * 1e6,
        "max_us": float(r["lateness_max_s"]) * 1e6,
        "overruns": int(r["overruns"]),
        "points": int(r["paced_points"]),
        "achieved": float(r["achieved_factor"]),
        "load": load,
        "received": received,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stop-time", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=1)
    a = p.parse_args()
    print("| | lateness mean | p99 | max | points > one step late | achieved | load | messages to client |")
    print("|---|---|---|---|---|---|---|---|")
    for _ in range(a.repeat):
        for live in (False, True):
            m = measure(a.stop_time, live)
            name = "`--live`, a client subscribed to every topic" if live else "recorded, no live view"
            print(
                f"| {name} | {m['mean_us']:.0f} µs | {m['p99_us']:.0f} µs | {m['max_us']:.0f} µs | "
                f"{m['overruns']} of {m['points']} | {m['achieved']:.5f} | {m['load']:.1f} | "
                f"{m['received'] if live else '—'} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
