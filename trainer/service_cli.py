"""`avstudio trainer-service`: run the trainer service until SIGINT / SIGTERM."""

from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path
from typing import Annotated

import typer

from demos_store import credentials as bus_credentials
from demos_store.bus import BusUnavailableError, open_session, resolve_bus
from demos_store.bus_options import (
    DEFAULT_WAIT_S,
    ZenohConnect,
    ZenohWait,
    listen_option,
    mode_option,
)
from demos_store.cli_exit import RUNTIME, fail

REFUSED_HINT = (
    "give the studio's trainer credentials: --credentials <studio data>/credentials/trainer.json"
    " (or AVSTUDIO_CREDENTIALS)"
)


def trainer_service_command(
    data_dir: Annotated[
        Path,
        typer.Option(
            "--data-dir",
            envvar="AVSTUDIO_TRAINER_DATA",
            help="The service's own folder: demo store, jobs.sqlite, runs, policies.",
        ),
    ] = Path("data/trainer"),
    zenoh_connect: ZenohConnect = None,
    zenoh_listen: Annotated[
        list[str] | None, listen_option("a free loopback port in peer mode")
    ] = None,
    zenoh_mode: Annotated[str | None, mode_option("peer, client or router")] = None,
    zenoh_wait: ZenohWait = DEFAULT_WAIT_S,
    prefix: Annotated[
        str | None,
        typer.Option(
            "--prefix", help="Zenoh key prefix (default: AVSTUDIO_ZENOH_PREFIX or avstudio)."
        ),
    ] = None,
    credentials: Annotated[
        Path | None,
        typer.Option(
            "--credentials",
            envvar="AVSTUDIO_CREDENTIALS",
            help="trainer.json from the studio's credentials folder (<data>/credentials/): the "
            "Zenoh login and the key that signs published policies.",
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
    backend: Annotated[
        str,
        typer.Option(
            "--backend",
            help="local: each job in a worker process here; ray: each job a Ray task "
            "(docs/scale-out.md).",
        ),
    ] = "local",
    ray_address: Annotated[
        str | None,
        typer.Option(
            "--ray-address",
            help="With --backend ray: the cluster to join (auto, or HOST:PORT of the head). "
            "Default: a local Ray instance of --workers CPUs.",
        ),
    ] = None,
) -> None:
    """Ingest demos from Zenoh, run training jobs in worker processes, publish policies.

    Prints one JSON line {"ready": true, ...} on stdout once it listens.
    """
    from trainer.service import DEFAULT_CONFIGS, TrainerService

    if backend not in ("local", "ray") or (backend == "local" and ray_address):
        fail(f"--backend {backend!r}: give local or ray (--ray-address needs --backend ray)")

    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    trainer = None
    if credentials is not None:
        try:
            trainer = bus_credentials.load_trainer(credentials)
        except bus_credentials.CredentialsError as exc:
            fail(f"--credentials: {exc}")
    try:
        bus = resolve_bus(
            listen=zenoh_listen,
            connect=zenoh_connect,
            mode=zenoh_mode,
            prefix=prefix,
            login=trainer.login if trainer is not None else None,
            allow_router=True,
        )
    except ValueError as exc:
        fail(exc)
    if bus is None:
        fail("the trainer service needs the bus: --zenoh-listen off is no use")
    try:
        session = open_session(
            bus,
            wait_s=zenoh_wait,
            on_wait=lambda m: typer.echo(m, err=True),
            refused_hint=REFUSED_HINT,
        )
    except BusUnavailableError as exc:
        fail(exc, RUNTIME)
    service = TrainerService(
        session,
        data_dir,
        prefix=bus.prefix,
        configs_dir=configs or DEFAULT_CONFIGS,
        workers=workers,
        max_attempts=max_attempts,
        resync_s=resync_s,
        torch_threads=torch_threads,
        signing_key=trainer.signing_key if trainer is not None else None,
        backend=backend,
        ray_address=ray_address,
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
