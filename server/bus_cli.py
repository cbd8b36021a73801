"""`avstudio bus router`: a Python Zenoh router that stands in for `zenohd`.

`zenohd` is not on PyPI or Debian; a Python session in router mode routes for client-mode
sessions just as well on one host or a small network (docker-compose.yml runs the real
`eclipse/zenoh` image instead). Clients connect with `--zenoh-connect tcp/<host>:7447` (or
`AVSTUDIO_ZENOH_CONNECT`) and run in client mode: peers that do not listen would not get each
other's data through a router.

With `--credentials DIR` (a folder `avstudio serve` or `avstudio bus credentials` made) the
router admits only the users of its dictionary and applies the access control of
demos_store/bus_acl.py; `avstudio bus credentials --out DIR` makes such a folder (and the
`router.json5` that `zenohd -c` reads).
"""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path
from typing import Annotated

import typer
import zenoh

from demos_store import credentials as bus_credentials
from demos_store.bus import DEFAULT_PREFIX, BusConfig, check_prefix, split_endpoints
from demos_store.cli_exit import RUNTIME, fail

bus_app = typer.Typer(
    help="The Zenoh bus: a local router for studio, trainer service and robot bridge.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


@bus_app.callback()
def _group() -> None:
    """Zenoh bus commands."""


def router_config(
    listen: list[str],
    multicast: bool = False,
    *,
    dictionary_file: str | None = None,
    prefix: str = DEFAULT_PREFIX,
) -> zenoh.Config:
    """Router-mode config listening on `listen`, multicast scouting off unless asked for; with
    a users dictionary, authentication and access control on."""
    bus = BusConfig(
        mode="router",
        listen=listen,
        multicast=multicast,
        prefix=prefix,
        dictionary_file=dictionary_file,
    )
    return bus.to_zenoh()


def _prefix_option(value: str) -> str:
    try:
        return check_prefix(value)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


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
    credentials: Annotated[
        Path | None,
        typer.Option(
            "--credentials",
            envvar="AVSTUDIO_CREDENTIALS_DIR",
            help="A bus credentials folder (<studio data>/credentials, or `avstudio bus "
            "credentials --out DIR`): admit only its users, under the studio's access control.",
        ),
    ] = None,
    prefix: Annotated[
        str,
        typer.Option(
            "--prefix",
            envvar="AVSTUDIO_ZENOH_PREFIX",
            callback=_prefix_option,
            help="Key prefix the access control is written for.",
        ),
    ] = DEFAULT_PREFIX,
    no_auth: Annotated[
        bool,
        typer.Option(
            "--no-auth",
            help="Admit anyone who reaches the router (loopback experiments only; the default "
            "refuses to start without --credentials).",
        ),
    ] = False,
) -> None:
    """Route Zenoh traffic until SIGINT / SIGTERM; prints {"ready": true, ...} once listening."""
    endpoints = split_endpoints(listen or ["tcp/127.0.0.1:7447"]) or []
    dictionary = None
    if credentials is not None:
        try:
            bus_credentials.check_folder(credentials)
        except bus_credentials.CredentialsError as exc:
            fail(f"--credentials: {exc}")
        dictionary = str(bus_credentials.dictionary_path(credentials).resolve())
    elif not no_auth:
        fail(
            "give --credentials DIR (a studio's <data>/credentials, or make one with "
            "`avstudio bus credentials --out DIR`); --no-auth admits anyone who reaches it"
        )
    else:
        typer.echo("warning: --no-auth: this router admits anyone who reaches it", err=True)
    try:
        config = router_config(endpoints, multicast, dictionary_file=dictionary, prefix=prefix)
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        fail(f"cannot start the router on {endpoints}: {exc}", RUNTIME)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    ready = {"ready": True, "listen": endpoints, "zid": str(session.zid())}
    ready["authenticated"] = dictionary is not None
    print(json.dumps(ready), flush=True)
    try:
        stop.wait()
    finally:
        session.close()


@bus_app.command("credentials")
def credentials_command(
    out: Annotated[
        Path, typer.Option("--out", help="Folder to make (0700); an existing set is kept.")
    ],
    prefix: Annotated[
        str,
        typer.Option(
            "--prefix",
            envvar="AVSTUDIO_ZENOH_PREFIX",
            callback=_prefix_option,
            help="Key prefix the router.json5 access control is written for.",
        ),
    ] = DEFAULT_PREFIX,
    router_dir: Annotated[
        str | None,
        typer.Option(
            "--router-dir",
            help="Where the router will see this folder (its mount point; default: --out).",
        ),
    ] = None,
) -> None:
    """Make bus credentials for a router host or a compose volume: the Zenoh users dictionary,
    studio.json, trainer.json, robot.json, policy-signing.pub, and router.json5 (`zenohd -c`)."""
    try:
        made = bus_credentials.make(out)
        router = bus_credentials.write_router_config(out, prefix=prefix, router_dir=router_dir)
    except bus_credentials.CredentialsError as exc:
        fail(exc)
    except OSError as exc:
        fail(exc, RUNTIME)
    state = "made" if made else "kept (already there)"
    typer.echo(f"bus credentials {state} in {out}; zenohd config {router}")
    if made:
        typer.echo(
            f"give {out / 'trainer.json'} to the trainer service: avstudio trainer-service "
            f"--credentials {out / 'trainer.json'}"
        )


if __name__ == "__main__":
    bus_app()
