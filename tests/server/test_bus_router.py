"""`avstudio bus router`: two client-mode sessions exchange a sample only through it."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from demos_store.bus import BusConfig, BusUnavailableError, free_endpoint, open_session
from tests.polling import scaled, wait_for

REPO = Path(__file__).resolve().parents[2]


def test_a_router_without_credentials_refuses_to_start():
    result = subprocess.run(
        [sys.executable, "-m", "server.bus_cli", "router", "--listen", free_endpoint()],
        capture_output=True, text=True, cwd=REPO, timeout=scaled(60),
    )  # fmt: skip
    assert result.returncode == 2
    assert "give --credentials DIR" in result.stderr and "Traceback" not in result.stderr
    assert result.stdout == ""  # never printed ready: it did not listen


def test_two_clients_talk_through_the_python_router():
    endpoint = free_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "server.bus_cli", "router", "--listen", endpoint, "--no-auth"],
        stdout=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip
    try:
        ready = json.loads(router.stdout.readline())
        assert ready["ready"] and ready["listen"] == [endpoint]
        assert ready["authenticated"] is False  # --no-auth: it warns on stderr
        a = open_session(BusConfig(mode="client", connect=[endpoint]))
        b = open_session(BusConfig(mode="client", connect=[endpoint]))
        got: queue.Queue = queue.Queue()
        sub = b.declare_subscriber("avstudio/test/**", lambda s: got.put(s.payload.to_bytes()))

        def went_through() -> bytes | None:
            a.put("avstudio/test/hello", b"hi")  # again until the routes are up
            try:
                return got.get(timeout=0.1)
            except queue.Empty:
                return None

        assert wait_for(went_through, 30, 0.0, "a sample through the router") == b"hi"
        assert [str(z) for z in a.info.routers_zid()] == [ready["zid"]]  # its only link
        sub.undeclare()
        a.close()
        b.close()
    finally:
        router.send_signal(signal.SIGTERM)
        assert router.wait(scaled(10)) == 0


def test_a_client_waits_for_a_router_that_starts_late():
    """Compose starts the router and its clients together: a client must not give up at once."""
    endpoint = free_endpoint()
    waits: list[str] = []
    with pytest.raises(BusUnavailableError, match="no Zenoh router or studio answered"):
        open_session(BusConfig(mode="client", connect=[endpoint]), wait_s=0.3, on_wait=waits.append)
    assert len(waits) == 1 and endpoint in waits[0]

    waiting = threading.Event()  # the client found no router and is retrying

    def late_router():
        assert waiting.wait(scaled(60)), "the client never said it was waiting"
        return subprocess.Popen(
            [sys.executable, "-m", "server.bus_cli", "router", "--listen", endpoint, "--no-auth"],
            stdout=subprocess.PIPE, text=True, cwd=REPO,
        )  # fmt: skip

    with ThreadPoolExecutor(1) as pool:
        router_future = pool.submit(late_router)
        try:
            config = BusConfig(mode="client", connect=[endpoint])
            session = open_session(config, wait_s=scaled(60), on_wait=lambda _: waiting.set())
            session.close()
        finally:
            router = router_future.result()
            router.send_signal(signal.SIGTERM)
            router.wait(scaled(10))


@pytest.mark.parametrize("command", ["trainer-service", "serve"])
def test_the_clis_say_which_router_is_missing(tmp_path, command):
    endpoint = free_endpoint()
    args = [sys.executable, "-m", "server.cli", command, "--data-dir", str(tmp_path)]
    args += ["--zenoh-mode", "client", "--zenoh-connect", endpoint, "--zenoh-wait", "0.5"]
    if command == "serve":
        args += ["--api-port", "0", "--no-defaults"]
    done = subprocess.run(args, capture_output=True, text=True, cwd=REPO, timeout=scaled(120))
    assert done.returncode == 1, done.stderr  # the input was fine, the router is not there
    assert f"error: no Zenoh router or studio answered at {endpoint}" in done.stderr
    assert "Traceback" not in done.stderr


def test_bus_credentials_makes_a_set_once(tmp_path):
    """`avstudio bus credentials --out DIR`: a router host's or compose volume's set."""
    out = tmp_path / "creds"
    args = [sys.executable, "-m", "server.cli", "bus", "credentials", "--out", str(out)]
    first = subprocess.run(args, capture_output=True, text=True, cwd=REPO, timeout=scaled(120))
    assert first.returncode == 0, first.stderr
    assert f"avstudio trainer-service --credentials {out / 'trainer.json'}" in first.stdout
    trainer = (out / "trainer.json").read_bytes()
    again = subprocess.run(
        [*args, "--prefix", "site/a"], capture_output=True, text=True, cwd=REPO, timeout=scaled(120)
    )
    assert again.returncode == 0 and "kept (already there)" in again.stdout
    assert (out / "trainer.json").read_bytes() == trainer  # never overwritten
    assert '"site/a/policy/*"' in (out / "router.json5").read_text()  # rules for the new prefix
    bad = subprocess.run(
        [*args, "--prefix", "a/*"], capture_output=True, text=True, cwd=REPO, timeout=scaled(120)
    )
    assert bad.returncode == 2 and "Invalid value" in bad.stderr  # a usage error, one box
    assert "Traceback" not in bad.stderr
