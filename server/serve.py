"""``avstudio serve``: the studio in one process (FastAPI + viser + a Zenoh peer + the store).

On a fresh data directory it stores a default VR scene and one example fault, generates the
token (printed once, kept in ``<data-dir>/token``) and, with ``--tls``, a self-signed
certificate. Binds 127.0.0.1 unless ``--host`` says otherwise.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from server.studio import StudioConfig

log = logging.getLogger("avstudio.serve")


def serve_command(
    host: Annotated[
        str, typer.Option(help="Interface to bind; 0.0.0.0 for headsets on the LAN.")
    ] = "127.0.0.1",
    api_port: Annotated[int, typer.Option(help="REST API, web pages and XR socket.")] = 8000,
    viser_port: Annotated[int, typer.Option(help="viser operator page.")] = 8080,
    data_dir: Annotated[
        Path, typer.Option(envvar="AVSTUDIO_DATA", help="Store, token, certificate, policies.")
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
        str,
        typer.Option(
            envvar="AVSTUDIO_ZENOH_LISTEN",
            help="Zenoh endpoint(s) to listen on, comma-separated; 'off' for no bus.",
        ),
    ] = "tcp/127.0.0.1:7447",
    defaults: Annotated[
        bool, typer.Option("--defaults/--no-defaults", help="Seed a fresh data dir.")
    ] = True,
) -> None:
    """Start the operator studio: REST API + web pages, viser scenes, Zenoh, the store."""
    import uvicorn

    from server.app import create_app
    from server.defaults import seed_defaults
    from server.studio import Studio
    from server.viser_app import ViserFrontend

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if (cert is None) != (key is None):
        raise typer.BadParameter("give --cert and --key together (or neither for self-signed)")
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
    )
    studio = Studio(config)
    ssl = {}
    if tls:
        if cert is None:
            from server.tls import self_signed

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
        if zenoh_listen.strip().lower() != "off":
            _attach_bus(studio, zenoh_listen)
        ViserFrontend(studio, host=host, port=viser_port)
        app = create_app(studio)
        _banner(studio)
        uvicorn.Server(
            uvicorn.Config(app, host=host, port=api_port, log_level="warning", **ssl)
        ).run()
    finally:
        studio.close()
        if studio.bus is not None:
            studio.bus.close()


def _attach_bus(studio, listen: str) -> None:
    from demos_store.bus import BusConfig, open_session

    endpoints = [e.strip() for e in listen.split(",") if e.strip()]
    try:
        session = open_session(BusConfig.from_env(listen=endpoints))
    except Exception as exc:  # a busy port must not keep the studio from starting
        typer.echo(
            f"warning: no Zenoh bus ({exc}); demos are stored but not streamed. "
            "Pick another --zenoh-listen endpoint.",
            err=True,
        )
        return
    studio.attach_bus(session, BusConfig.from_env().prefix)


def _banner(studio) -> None:
    api = studio.api_url
    lines = [
        "",
        "AV Studio is running",
        f"  studio (web UI):   {api}/#token={studio.token}",
        f"  fault queue:       {api}/queue.html",
        f"  viser scene:       {studio.viser_url()}",
        f"  REST API docs:     {api}/api/docs",
        f"  data directory:    {studio.data_dir.resolve()}",
    ]
    if studio.bus is not None:
        lines.append(f"  Zenoh demos:       {studio.prefix}/demos/** (accepted demos)")
    if studio.token_is_new:
        lines.append(f"  token (new, kept in {studio.data_dir / 'token'}): {studio.token}")
    else:
        lines.append(f"  token:             {studio.token}")
    if studio.config.tls:
        lines.append("  TLS: self-signed certificate, accept the browser warning once")
    lines.append("")
    typer.echo("\n".join(lines))
