"""`avstudio trainer-service`: run the trainer service until SIGINT / SIGTERM."""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
from pathlib import Path
from typing import Annotated

import typer

from demos_store.bus import CONNECT_WAIT_S, BusConfig, BusUnavailableError, open_session


def _endpoints(values: list[str] | None) -> list[str] | None:
    if not values:
        return None
    return [e.strip() for v in values for e in v.split(",") if e.strip()]


def trainer_service_command(
    data_dir: Annotated[
        Path,
        typer.Option(
            "--data-dir",
            envvar="AVSTUDIO_TRAINER_DATA",
            help="The service's own folder: demo store, jobs.sqlite, runs, policies.",
        ),
    ] = Path("data/trainer"),
    zenoh_connect: Annotated[
        list[str] | None,
        typer.Option(
            "--zenoh-connect",
            help="Zenoh endpoint(s) to connect to, e.g. tcp/zenoh:7447 (repeat or comma-separate;"
            " default: AVSTUDIO_ZENOH_CONNECT).",
        ),
    ] = None,
    zenoh_listen: Annotated[
        list[str] | None,
        typer.Option(
            "--zenoh-listen",
            help="Zenoh endpoint(s) to listen on (default: AVSTUDIO_ZENOH_LISTEN).",
        ),
    ] = None,
    zenoh_mode: Annotated[
        str | None,
        typer.Option(
            "--zenoh-mode",
            help="peer, client or router (default: AVSTUDIO_ZENOH_MODE, else client when only "
            "--zenoh-connect is given, else peer).",
        ),
    ] = None,
    zenoh_wait: Annotated[
        float,
        typer.Option(
            "--zenoh-wait", min=0, help="Seconds a client session waits for its Zenoh router."
        ),
    ] = CONNECT_WAIT_S,
    prefix: Annotated[
        str | None,
        typer.Option(
            "--prefix", help="Zenoh key prefix (default: AVSTUDIO_ZENOH_PREFIX or avstudio)."
        ),
    ] = None,
    configs: Annotated[
        Path | None,
        typer.Option(
            "--configs", envvar="AVSTUDIO_CONFIGS", help="Folder of method configs (rl.yaml, ...)."
        ),
    ] = None,
    workers: Annotated[
        int,
        typer.Option(
            "--workers", min=1, envvar="AVSTUDIO_TRAINER_WORKERS", help="Jobs that train at once."
        ),
    ] = 1,
    max_attempts: Annotated[
        int,
        typer.Option("--max-attempts", min=1, help="Starts of a job before a crash fails it."),
    ] = 3,
    resync_s: Annotated[
        float, typer.Option("--resync-s", min=0.1, help="Seconds between demo catch-up rounds.")
    ] = 10.0,
    torch_threads: Annotated[
        int,
        typer.Option(
            "--torch-threads",
            min=1,
            envvar="AVSTUDIO_TORCH_THREADS",
            help="Torch threads of each worker.",
        ),
    ] = 1,
    log_level: Annotated[str, typer.Option("--log-level", help="Python log level.")] = "INFO",
) -> None:
    """Ingest demos from Zenoh, run training jobs in worker processes, publish policies.

    Prints one JSON line {"ready": true, ...} on stdout once it listens.
    """
    from trainer.service import DEFAULT_CONFIGS, TrainerService

    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    overrides: dict[str, object] = {}
    if (connect := _endpoints(zenoh_connect)) is not None:
        overrides["connect"] = connect
    if (listen := _endpoints(zenoh_listen)) is not None:
        overrides["listen"] = listen
    if prefix is not None:
        overrides["prefix"] = prefix
    bus = BusConfig.from_env()
    values = {**bus.__dict__, **overrides}
    if zenoh_mode is not None:
        values["mode"] = zenoh_mode
    elif "AVSTUDIO_ZENOH_MODE" not in os.environ and values["connect"] and not values["listen"]:
        values["mode"] = "client"
    try:
        bus = BusConfig(**values)  # type: ignore[arg-type]
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    try:
        session = open_session(bus, wait_s=zenoh_wait, on_wait=lambda m: typer.echo(m, err=True))
    except BusUnavailableError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    service = TrainerService(
        session,
        data_dir,
        prefix=bus.prefix,
        configs_dir=configs or DEFAULT_CONFIGS,
        workers=workers,
        max_attempts=max_attempts,
        resync_s=resync_s,
        torch_threads=torch_threads,
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    ready = {
        "ready": True,
        "data_dir": str(data_dir),
        "prefix": bus.prefix,
        "mode": bus.mode,
        "recovered": service.recovered,
        "stray_workers": service.stray_workers,
        "demos": service.store.count(),
        "policies": [i.version for i in service.registry.list()],
    }
    print(json.dumps(ready), flush=True)
    try:
        stop.wait()
    finally:
        service.close()
        session.close()


if __name__ == "__main__":  # python -m trainer.service_cli (what `avstudio trainer-service` runs)
    typer.run(trainer_service_command)
