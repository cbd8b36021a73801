"""Benchmark the studio's teleop path and point-cloud streaming against bare baselines.

Teleop: WebXR clients (``websockets``) stream grip poses at 60 Hz with squeeze held to a real
studio on loopback (uvicorn + FastAPI + the session control loop at 25 Hz); the controller
moves on a 30 mm circle, so every control tick servos the TCP one step. Each ``state`` answer
echoes ``t`` of the newest pose the step applied; latency = receipt time - that pose's send
time, i.e. input message -> (wait for the tick) -> env step -> update sent -> received. Run
with 1 and 8 concurrent sessions. Baselines in the same run: a bare ``env.step`` and a bare
WebSocket echo round trip on the same uvicorn.

Point cloud: a viser tab (protocol-level client) receives a 200k-point float32 cloud that the
server replaces as fast as it can for a few seconds; delivered updates per second vs. a bare
``websockets`` server sending the same 2.4 MB payload to one client.

    python bench/teleop.py [--json] [--seconds 5]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

RATE_HZ = 60.0


def pct(values, q):
    return float(np.percentile(np.asarray(values), q)) if values else math.nan


def start_uvicorn(app, port=0):
    import socket

    import uvicorn

    if port == 0:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.01)
    return server, thread, port


async def xr_client(port, session_id, token, seconds, latencies, phase):
    import websockets

    url = f"ws://127.0.0.1:{port}/api/sessions/{session_id}/xr?token={token}"
    async with websockets.connect(url, max_size=None) as ws:
        await ws.recv()  # the first state

        async def reader():
            async for raw in ws:
                msg = json.loads(raw)
                if msg.get("type") == "state" and "t" in msg:
                    latencies.append(time.perf_counter() - msg["t"])

        task = asyncio.create_task(reader())
        t0 = time.perf_counter()
        n = 0
        while time.perf_counter() - t0 < seconds:
            a = 2 * math.pi * (time.perf_counter() - t0) / 2.0 + phase
            pose = {
                "type": "pose",
                "t": time.perf_counter(),
                "position": [0.03 * math.cos(a) - 0.03, 1.2, 0.03 * math.sin(a)],
                "xyzw": [0, 0, 0, 1],
                "squeeze": True,
                "trigger": False,
            }
            await ws.send(json.dumps(pose))
            n += 1
            await asyncio.sleep(max(0.0, t0 + n / RATE_HZ - time.perf_counter()))
        await asyncio.sleep(0.1)
        task.cancel()


async def _clients(port, session_ids, token, seconds) -> list[float]:
    lat: list[float] = []
    await asyncio.gather(
        *(xr_client(port, sid, token, seconds, lat, i * 0.7) for i, sid in enumerate(session_ids))
    )
    return lat


def run_clients(port, session_ids, token, seconds) -> list[float]:
    """The XR clients in their own process (as a browser is), latencies back as JSON."""
    import subprocess

    args = [sys.executable, __file__, "--xr-clients", str(port), token, str(seconds), *session_ids]
    out = subprocess.run(args, capture_output=True, text=True, check=True, timeout=seconds + 60)
    return json.loads(out.stdout)


def bench_teleop(seconds: float) -> dict:
    from fastapi import WebSocket, WebSocketDisconnect
    from starlette.routing import WebSocketRoute

    from server.core.studio import Studio, StudioConfig
    from server.web.app import create_app
    from twin import BinPickingEnv

    # baseline 1: a bare env step
    env = BinPickingEnv(pool_size=2)
    env.reset(seed=0)
    steps = []
    for i in range(2000):
        a = np.zeros(6, dtype=np.float32)
        a[i % 2] = 0.3 if (i // 2) % 2 else -0.3
        t = time.perf_counter()
        env.step(a)
        steps.append(time.perf_counter() - t)
    # baseline 2: a bare WebSocket echo on the same uvicorn
    tmp = tempfile.mkdtemp(prefix="avstudio-bench-")
    studio = Studio(
        StudioConfig(data_dir=Path(tmp), viser_port=None, env_options={"pool_size": 2}, token="b")
    )
    app = create_app(studio)

    async def echo(ws: WebSocket):
        await ws.accept()
        try:
            while True:
                await ws.send_text(await ws.receive_text())
        except WebSocketDisconnect:
            pass

    app.router.routes.insert(0, WebSocketRoute("/bench/echo", echo))  # before the pages at /
    server, thread, port = start_uvicorn(app)
    out = {
        "env_step_ms": {"p50": pct(steps, 50) * 1e3, "p99": pct(steps, 99) * 1e3},
    }
    try:
        rtt = asyncio.run(_echo_at(port))
        out["ws_echo_ms"] = {"p50": pct(rtt, 50) * 1e3, "p99": pct(rtt, 99) * 1e3}
        for n in (1, 8):
            sessions = [
                studio.create_session(mode="vr", operator=f"bench{i}", input_device="webxr", seed=i)
                for i in range(n)
            ]
            lat = run_clients(port, [s.id for s in sessions], studio.token, seconds)
            stepped = sum(s.state()["step"] for s in sessions)
            for s in sessions:
                studio.close_session(s.id)
            p50, p99 = pct(lat, 50) * 1e3, pct(lat, 99) * 1e3
            out[f"sessions_{n}"] = {
                "latency_ms": {"p50": p50, "p99": p99, "max": max(lat) * 1e3},
                "updates": len(lat),
                "steps_per_s_per_session": stepped / n / seconds,
                "p99_vs_ws_echo_p99": p99 / out["ws_echo_ms"]["p99"],
                "p50_vs_env_step_p50": p50 / out["env_step_ms"]["p50"],
            }
    finally:
        server.should_exit = True
        thread.join(timeout=5)
        studio.close()
    return out


async def _echo_at(port):
    import websockets

    out = []
    async with websockets.connect(f"ws://127.0.0.1:{port}/bench/echo") as ws:
        for _ in range(300):
            t = time.perf_counter()
            await ws.send(json.dumps({"t": t, "position": [0.1, 1.2, -0.3]}))
            await ws.recv()
            out.append(time.perf_counter() - t)
            await asyncio.sleep(1 / RATE_HZ)
    return out


def bench_cloud(seconds: float, n_points: int = 200_000) -> dict:
    import viser

    from server.viser.protocol import ViserProtocolClient

    rng = np.random.default_rng(0)
    clouds = [rng.uniform(-0.2, 0.2, (n_points, 3)).astype(np.float32) for _ in range(4)]
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    connected = threading.Event()
    handles = {}

    def on_connect(client):
        handles["cloud"] = client.scene.add_point_cloud(
            "/scene/cloud", clouds[0], colors=(90, 200, 140), point_size=0.002, precision="float32"
        )
        connected.set()

    server.on_client_connect(on_connect)
    client = ViserProtocolClient(server.get_port())
    try:
        connected.wait(10)
        client.wait_for(lambda x: x["type"] == "PointCloudMessage")
        bytes0 = client.bytes
        t0 = time.perf_counter()
        sent = 0
        while time.perf_counter() - t0 < seconds:
            handles["cloud"].points = clouds[sent % len(clouds)]
            sent += 1
            time.sleep(0.001)
        time.sleep(0.3)
        elapsed = time.perf_counter() - t0
        received = [
            m
            for m in client.messages
            if m["type"] == "SceneNodeUpdateMessage" and "points" in m.get("updates", {})
        ]
        viser_rate = len(received) / elapsed
        mb = (client.bytes - bytes0) / 2**20 / elapsed
        full = all(m["updates"]["points"].size == n_points * 3 for m in received)
    finally:
        client.close()
        server.stop()
    base_rate = _raw_ws_rate(clouds[0].tobytes(), seconds)
    return {
        "points": n_points,
        "viser_updates_per_s": viser_rate,
        "viser_mb_per_s": mb,
        "server_sets": sent,
        "every_update_complete": full,
        "raw_ws_updates_per_s": base_rate,
        "ratio_vs_raw_ws": viser_rate / base_rate,
    }


def _raw_ws_rate(payload: bytes, seconds: float) -> float:
    import websockets
    from websockets.sync.client import connect
    from websockets.sync.server import serve

    stop = threading.Event()

    def handler(ws):
        while not stop.is_set():
            try:
                ws.send(payload)
            except websockets.ConnectionClosed:
                return

    with serve(handler, "127.0.0.1", 0, max_size=None, compression=None) as srv:
        port = srv.socket.getsockname()[1]
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        with connect(f"ws://127.0.0.1:{port}", max_size=None, compression=None) as ws:
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                ws.recv()
                n += 1
            rate = n / (time.perf_counter() - t0)
            stop.set()
        srv.shutdown()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seconds", type=float, default=5.0, help="per teleop run")
    parser.add_argument("--xr-clients", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.xr_clients:  # PORT TOKEN SECONDS SESSION...: the client side of bench_teleop
        port, token, secs, *ids = args.xr_clients
        print(json.dumps(asyncio.run(_clients(int(port), ids, token, float(secs)))))
        return
    # viser prints its banner to stdout whatever `verbose` says: keep stdout for the result
    with contextlib.redirect_stdout(sys.stderr):
        result = {"teleop": bench_teleop(args.seconds), "cloud": bench_cloud(3.0)}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    t, c = result["teleop"], result["cloud"]
    e, w = t["env_step_ms"], t["ws_echo_ms"]
    print(f"env.step baseline        p50 {e['p50']:.3f} ms  p99 {e['p99']:.3f} ms")
    print(f"WebSocket echo baseline  p50 {w['p50']:.2f} ms  p99 {w['p99']:.2f} ms")
    for n in (1, 8):
        s = t[f"sessions_{n}"]
        print(
            f"XR pose -> step -> state, {n} session(s) at 60 Hz:"
            f" p50 {s['latency_ms']['p50']:.1f} ms"
            f"  p99 {s['latency_ms']['p99']:.1f} ms  ({s['steps_per_s_per_session']:.1f} steps/s"
            f" per session; p99 = {s['p99_vs_ws_echo_p99']:.1f}x echo p99)"
        )
    print(
        f"200k-point float32 cloud to a viser tab: {c['viser_updates_per_s']:.1f} updates/s"
        f" ({c['viser_mb_per_s']:.0f} MB/s); raw WebSocket {c['raw_ws_updates_per_s']:.1f}/s"
        f" (ratio {c['ratio_vs_raw_ws']:.2f})"
    )


if __name__ == "__main__":
    main()
