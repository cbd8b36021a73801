"""`avstudio bus router`: two client-mode sessions exchange a sample only through it."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
from pathlib import Path

from demos_store.bus import BusConfig, free_endpoint, open_session

REPO = Path(__file__).resolve().parents[2]


def test_two_clients_talk_through_the_python_router():
    endpoint = free_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "server.bus_cli", "router", "--listen", endpoint],
        stdout=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip
    try:
        ready = json.loads(router.stdout.readline())
        assert ready["ready"] and ready["listen"] == [endpoint]
        a = open_session(BusConfig(mode="client", connect=[endpoint]))
        b = open_session(BusConfig(mode="client", connect=[endpoint]))
        got: queue.Queue = queue.Queue()
        sub = b.declare_subscriber("avstudio/test/**", lambda s: got.put(s.payload.to_bytes()))
        for attempt in range(50):
            a.put("avstudio/test/hello", f"hi {attempt}".encode())
            try:
                assert got.get(timeout=0.1).startswith(b"hi ")
                break
            except queue.Empty:
                continue
        else:
            raise AssertionError("no sample went through the router")
        assert [str(z) for z in a.info.routers_zid()] == [ready["zid"]]  # its only link
        sub.undeclare()
        a.close()
        b.close()
    finally:
        router.send_signal(signal.SIGTERM)
        assert router.wait(10) == 0
