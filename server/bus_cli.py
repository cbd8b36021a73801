"""`avstudio bus router`: a Python Zenoh router that stands in for `zenohd`.

`zenohd` is not on PyPI or Debian; a Python session in router mode routes for client-mode
sessions just as well on one host or a small network (docker-compose.yml runs the real
`eclipse/zenoh` image instead). Clients connect with `--zenoh-connect tcp/<host>:7447` (or
`AVSTUDIO_ZENOH_CONNECT`) and run in client mode: peers that do not listen would not get each
other's data through a router.
"""

from __future__ import annotations

import json
import signal
import threading
from typing import Annotated

import typer
import zenoh

bus_app = typer.Typer(
    help="The Zenoh bus: a local router for studio, trainer service and robot bridge.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


@bus_app.callback()
def _group() -> None:
    """Zenoh bus commands."""


def router_config(listen: list[str], multicast: bool = False) -> zenoh.Config:
    """Router-mode config listening on `listen`, multicast scouting off unless asked for."""
    config = {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": multicast}},
    }
    return zenoh.Config.from_json5(json.dumps(config))


@bus_app.command("router")
def router_command(
    listen: Annotated[
        list[str] | None,
        typer.Option(
            "--listen",
            envvar="AVSTUDIO_ROUTER_LISTEN",
            help="Endpoint(s) to listen on (repeat or comma-separate). Default tcp/127.0.0.1:7447;"
            " use tcp/0.0.0.0:7447 to serve other hosts.",
        ),
    ] = None,
    multicast: Annotated[
        bool, typer.Option("--multicast/--no-multicast", help="Answer multicast scouting.")
    ] = False,
) -> None:
    """Route Zenoh traffic until SIGINT / SIGTERM; prints {"ready": true, ...} once listening."""
    endpoints = [e.strip() for v in (listen or ["tcp/127.0.0.1:7447"]) for e in v.split(",")]
    endpoints = [e for e in endpoints if e]
    try:
        session = zenoh.open(router_config(endpoints, multicast))
    except zenoh.ZError as exc:
        typer.echo(f"cannot start the router on {endpoints}: {exc}", err=True)
        raise typer.Exit(1) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(json.dumps({"ready": True, "listen": endpoints, "zid": str(session.zid())}), flush=True)
    try:
        stop.wait()
    finally:
        session.close()


if __name__ == "__main__":
    bus_app()
