"""``avstudio serve``: the studio in one process (FastAPI + viser + a Zenoh peer + the store).

On a fresh data directory it stores a default VR scene and one example fault, generates the
token (printed once, kept in ``<data-dir>/token``) and, with ``--tls``, a self-signed
certificate. Binds 127.0.0.1 unless ``--host`` says otherwise; viser always listens on
127.0.0.1 and browsers reach it through the API port at ``/viser/`` (server/web/viser_proxy.py).
"""

from __future__ import annotations

import logging
import os
import sqlite3
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from demos_store import credentials
from demos_store.bus import DEFAULT_ENDPOINT, BusUnavailableError, open_session, resolve_bus
from demos_store.bus_options import (
    DEFAULT_WAIT_S,
    ZenohConnect,
    ZenohWait,
    listen_option,
    mode_option,
)
from demos_store.cli_exit import RUNTIME, fail
from server.core.storage import unwritable_reason
from server.core.studio import Studio, StudioConfig
from server.web.tls import self_signed

log = logging.getLogger("avstudio.serve")


def serve_command(
    host: Annotated[
        str, typer.Option(help="Interface to bind; 0.0.0.0 for headsets on the LAN.")
    ] = "127.0.0.1",
    api_port: Annotated[int, typer.Option(help="REST API, web pages and XR socket.")] = 8000,
    viser_port: Annotated[
        int,
        typer.Option(
            help="viser's internal port, on 127.0.0.1 only; browsers open viser through the API "
            "port at /viser/ (behind the token)."
        ),
    ] = 8080,
    data_dir: Annotated[
        Path,
        typer.Option(
            envvar="AVSTUDIO_DATA", help="Store, token, certificate, policies, bus credentials."
        ),
    ] = Path("data"),
    token: Annotated[
        str | None,
        typer.Option(envvar="AVSTUDIO_TOKEN", help="Bearer token (default: <data-dir>/token)."),
    ] = None,
    tls: Annotated[
        bool, typer.Option("--tls/--no-tls", help="HTTPS on the API port (WebXR on the LAN).")
    ] = False,
    cert: Annotated[
        Path | None, typer.Option(help="PEM certificate (default: self-signed).")
    ] = None,
    key: Annotated[Path | None, typer.Option(help="PEM private key for --cert.")] = None,
    max_upload_mb: Annotated[float, typer.Option(help="Largest scene upload.")] = 200.0,
    zenoh_listen: Annotated[
        list[str] | None, listen_option("tcp/127.0.0.1:7447 in peer mode; 'off': no bus")
    ] = None,
    zenoh_connect: ZenohConnect = None,
    zenoh_mode: Annotated[str | None, mode_option("peer or client (behind a router)")] = None,
    zenoh_wait: ZenohWait = DEFAULT_WAIT_S,
    defaults: Annotated[
        bool, typer.Option("--defaults/--no-defaults", help="Seed a fresh data dir.")
    ] = True,
    handoff_key: Annotated[
        str | None,
        typer.Option(
            envvar="AVSTUDIO_HANDOFF_KEY",
            help="Real-robot hand-off: put every session step's TCP pose on this Zenoh key as "
            "ROS 2 PoseStamped CDR (e.g. avstudio/robot/tcp_target; needs the bus).",
        ),
    ] = None,
    handoff_frame: Annotated[
        str,
        typer.Option(envvar="AVSTUDIO_HANDOFF_FRAME", help="frame_id of the hand-off poses."),
    ] = "world",
    tab_grace_s: Annotated[
        float,
        typer.Option(
            min=1.0,
            help="A session opened for a browser tab (close_with_tab) closes once no viser tab "
            "or XR socket has shown it for this long; its recording is kept as pending.",
        ),
    ] = 60.0,
    warm_perception: Annotated[
        bool,
        typer.Option(
            "--warm-perception/--no-warm-perception",
            envvar="AVSTUDIO_WARM_PERCEPTION",
            help="Build the built-in part models in a background thread at start, so the first "
            "scan (POST /api/perceive, /api/scenes) does not pay them; default: on first use.",
        ),
    ] = False,
) -> None:
    """Start the operator studio: REST API + web pages, viser scenes, Zenoh, the store."""
    # here, not at the top: every other `avstudio` command (and --help) imports this module,
    # and needs neither the web server, viser, nor the defaults' perception pipeline
    import uvicorn

    from server.core.defaults import seed_defaults
    from server.viser.app import ViserFrontend
    from server.web.app import create_app

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    os.umask(0o077)  # everything the studio writes in its data dir is the owner's alone
    bus = bus_config(zenoh_listen, zenoh_connect, zenoh_mode)
    if (cert is None) != (key is None):
        fail("give --cert and --key together (or neither for self-signed)")
    if cert is not None and not tls:
        tls = True
    config = StudioConfig(
        data_dir=data_dir,
        host=host,
        api_port=api_port,
        viser_port=viser_port,
        token=token,
        tls=tls,
        cert=cert,
        key=key,
        max_upload_mb=max_upload_mb,
        tab_grace_s=tab_grace_s,
    )
    if (why := unwritable_reason(data_dir)) is not None:  # one line, not a traceback
        fail(
            f"the data directory {data_dir} is not writable ({why}): give --data-dir a "
            f"writable folder (a read-only copy can be read with `avstudio demos list --data "
            f"{data_dir}`)"
        )
    try:
        studio = Studio(config)
    except (OSError, sqlite3.OperationalError) as exc:
        fail(f"cannot open the data directory {data_dir}: {exc}", RUNTIME)
    ssl = {}
    if tls:
        if cert is None:
            cert, key = self_signed(
                data_dir / "tls", [host] if host not in ("0.0.0.0", "::") else []
            )
        ssl = {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}
    try:
        if defaults:
            made = seed_defaults(studio)
            if made:
                typer.echo(
                    f"first start: default scene {made.get('scene_id')}, example fault "
                    f"{made.get('fault_id', '(none)')}"
                )
        credentials = _credentials(data_dir / "credentials")  # the studio reads the .pub there
        if bus is not None:
            _attach_bus(studio, bus, zenoh_wait, credentials)
        if handoff_key:
            _attach_handoff(studio, handoff_key, handoff_frame)
        # viser has no auth and no Origin check: loopback only, whatever --host says; the API
        # port relays it behind the token cookie (server/web/viser_proxy.py)
        ViserFrontend(studio, host="127.0.0.1", port=viser_port)
        studio.tabs.start()  # closes the sessions whose tab has gone (server.core.tab_sessions)
        app = create_app(studio)
        if warm_perception:  # a daemon thread: the API answers while it builds
            app.state.perception.warm_in_background()
        _banner(studio)
        uvicorn.Server(
            uvicorn.Config(app, host=host, port=api_port, log_level="warning", **ssl)
        ).run()
    finally:
        studio.close()
        if studio.bus is not None:
            studio.bus.close()


def bus_config(listen: list[str] | None, connect: list[str] | None, mode: str | None):
    """The studio's Zenoh session (`demos_store.bus.resolve_bus`; a peer listens on
    tcp/127.0.0.1:7447 by default). None: no bus ('off'). Credentials are added later."""
    try:
        return resolve_bus(
            listen=listen, connect=connect, mode=mode, default_listen=(DEFAULT_ENDPOINT,)
        )
    except ValueError as exc:
        fail(exc)


def _credentials(folder: Path) -> Path:
    """The bus credentials folder, made (and announced once) on first start."""
    try:
        made = credentials.make(folder)
    except credentials.CredentialsError as exc:
        fail(f"bus credentials: {exc}")
    except OSError as exc:
        fail(f"bus credentials: {exc}", RUNTIME)
    if made:
        trainer = folder / "trainer.json"
        typer.echo(
            f"first start: bus credentials made in {folder} (0700); give {trainer} to the "
            f"trainer service: avstudio trainer-service --credentials {trainer}"
        )
    return folder


def _attach_handoff(studio, key: str, frame_id: str) -> None:
    """Every session step's TCP pose to a robot (server.core.handoff; docs/closed_loop.md)."""
    from server.core.handoff import TcpTargetPublisher  # here: rosbags, only with a hand-off

    if studio.bus is None:
        typer.echo("warning: --handoff-key needs the Zenoh bus; no hand-off", err=True)
        return
    try:
        studio.handoff = TcpTargetPublisher(studio.bus, key, frame_id=frame_id)
    except Exception as exc:  # zenoh refuses a malformed key
        fail(f"--handoff-key {key!r}: {exc}")
    typer.echo(f"robot hand-off: session TCP poses on {key} (PoseStamped, frame {frame_id})")
    if not key.startswith(f"{studio.prefix}/robot/"):
        typer.echo(
            f"warning: the bus's access control lets the robot user (robot.json) receive only "
            f"{studio.prefix}/robot/**: {key} reaches no one",
            err=True,
        )


def _attach_bus(studio, bus, wait_s: float, credentials_dir: Path) -> None:
    """Open the bus with the studio's login; where it listens, only the dictionary's users get
    in, under the access control of demos_store/bus_acl.py."""
    try:
        login = credentials.load_login(credentials.login_file(credentials_dir, "studio"), "studio")
    except credentials.CredentialsError as exc:
        fail(f"bus credentials: {exc}")
    dictionary = str(credentials.dictionary_path(credentials_dir).resolve())
    bus = replace(bus, login=login, dictionary_file=dictionary)
    hint = (
        f"the router must admit this studio's credentials: `avstudio bus router --credentials "
        f"{credentials_dir}` (or, in compose, the shared credentials volume)"
    )
    try:
        session = open_session(
            bus, wait_s=wait_s, on_wait=lambda m: typer.echo(m, err=True), refused_hint=hint
        )
    except BusUnavailableError as exc:  # asked for a router: running without it would mislead
        fail(exc, RUNTIME)
    except Exception as exc:  # a busy port must not keep the studio from starting
        typer.echo(
            f"warning: no Zenoh bus ({exc}); demos are stored but not streamed. "
            "Pick another --zenoh-listen endpoint.",
            err=True,
        )
        return
    studio.attach_bus(session, bus.prefix)
    studio.bus_config = bus
    studio.bus_credentials = credentials_dir


def _trainer_command(studio, bus) -> str:
    """The trainer-service line for this studio: where to connect, which credentials."""
    endpoint = (bus.connect if bus.mode == "client" else bus.listen or ["ENDPOINT"])[0]
    endpoint = endpoint.replace("0.0.0.0", "<this host>").replace("[::]", "<this host>")
    trainer = getattr(studio, "bus_credentials", Path("credentials")) / "trainer.json"
    return f"avstudio trainer-service --zenoh-connect {endpoint} --credentials {trainer}"


def _banner(studio) -> None:
    api = studio.api_url
    lines = [
        "",
        "AV Studio is running",
        f"  studio (web UI):   {api}/" + (f"#token={studio.token}" if studio.token_is_new else ""),
        f"  fault queue:       {api}/queue.html",
        f"  viser scene:       {studio.viser_url()} (opens after the studio link)",
        f"  REST API docs:     {api}/api/docs",
        f"  data directory:    {studio.data_dir.resolve()}",
    ]
    bus = getattr(studio, "bus_config", None)
    if studio.bus is not None and bus is not None:
        where = ", ".join(bus.listen) if bus.listen else "-"
        connect = ", ".join(bus.connect) or "-"
        lines.append(f"  Zenoh ({bus.mode}):".ljust(21) + f"listen {where}; connect {connect}")
        lines.append(f"  Zenoh demos:       {studio.prefix}/demos/** (accepted demos)")
        lines.append(f"  trainer service:   {studio.prefix}/train/** (POST /api/train)")
        lines.append(f"  start the trainer: {_trainer_command(studio, bus)}")
    # The token is shown once, when it is made (in the link above); never again on a later
    # start, where logs and terminal scrollback would collect copies of it.
    kept = studio.data_dir / "token"
    if studio.token_is_new:
        lines.append(f"  token:             new, kept in {kept} (0600); shown only this once")
    elif studio.config.token or os.environ.get("AVSTUDIO_TOKEN"):
        lines.append("  token:             the one given (--token / AVSTUDIO_TOKEN)")
    else:
        lines.append(f"  token:             in {kept} (paste it on the start page)")
    if studio.config.tls:
        lines.append("  TLS: self-signed certificate, accept the browser warning once")
    lines.append("")
    typer.echo("\n".join(lines))
