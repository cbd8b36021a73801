"""Zenoh session configuration: explicit loopback endpoints, multicast scouting off by default.

Multicast scouting is off because a studio on a shared network must not pick up (or leak to)
another team's sessions; peers meet only on the endpoints you name. The defaults let a server
listen on ``tcp/127.0.0.1:7447`` and a trainer on the same host connect to it; put a ``zenohd``
(or a Python router session) in between for several hosts.

Environment overrides (all optional): ``AVSTUDIO_ZENOH_MODE``, ``AVSTUDIO_ZENOH_LISTEN`` and
``AVSTUDIO_ZENOH_CONNECT`` (comma-separated endpoints), ``AVSTUDIO_ZENOH_MULTICAST`` (1/0),
``AVSTUDIO_ZENOH_PREFIX``.
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

DEFAULT_PREFIX = "avstudio"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# How long the CLIs' client sessions wait for their router: compose starts them together.
CONNECT_WAIT_S = 30.0
_FORBIDDEN = set("*$?#")


def check_prefix(prefix: str) -> str:
    """A key prefix is one or more plain chunks: no wildcards, no empty chunks."""
    chunks = prefix.split("/")
    if not prefix or any(not c or _FORBIDDEN & set(c) or c.startswith("@") for c in chunks):
        raise ValueError(f"invalid Zenoh key prefix {prefix!r}: use plain chunks like 'avstudio'")
    return prefix


@dataclass
class BusConfig:
    """How to open a Zenoh session; ``to_zenoh()`` builds the JSON5 config."""

    mode: str = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast: bool = False
    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"Zenoh mode must be peer, client or router, not {self.mode!r}")
        check_prefix(self.prefix)

    @classmethod
    def from_env(cls, **defaults: object) -> BusConfig:
        """Defaults overridden by ``AVSTUDIO_ZENOH_*`` variables."""

        def endpoints(name: str) -> list[str] | None:
            raw = os.environ.get(name)
            return [e.strip() for e in raw.split(",") if e.strip()] if raw is not None else None

        values: dict[str, object] = dict(defaults)
        if (mode := os.environ.get("AVSTUDIO_ZENOH_MODE")) is not None:
            values["mode"] = mode
        if (listen := endpoints("AVSTUDIO_ZENOH_LISTEN")) is not None:
            values["listen"] = listen
        if (connect := endpoints("AVSTUDIO_ZENOH_CONNECT")) is not None:
            values["connect"] = connect
        if (multicast := os.environ.get("AVSTUDIO_ZENOH_MULTICAST")) is not None:
            values["multicast"] = multicast.strip().lower() in ("1", "true", "yes")
        if (prefix := os.environ.get("AVSTUDIO_ZENOH_PREFIX")) is not None:
            values["prefix"] = prefix
        return cls(**values)  # type: ignore[arg-type]

    def to_json(self) -> dict[str, object]:
        config: dict[str, object] = {
            "mode": self.mode,
            "scouting": {"multicast": {"enabled": self.multicast}},
        }
        # Zenoh's own default listens on every interface; ours stays on loopback.
        listen = self.listen or (["tcp/127.0.0.1:0"] if self.mode != "client" else [])
        if listen:
            config["listen"] = {"endpoints": list(listen)}
        if self.connect:
            config["connect"] = {"endpoints": list(self.connect)}
        return config

    def to_zenoh(self) -> zenoh.Config:
        return zenoh.Config.from_json5(json.dumps(self.to_json()))


class BusUnavailableError(ConnectionError):
    """A client session found nothing to connect to at its endpoints."""


def open_session(
    config: BusConfig | None = None,
    *,
    wait_s: float = 0.0,
    on_wait: Callable[[str], None] | None = None,
) -> zenoh.Session:
    """Open a session (default: a loopback peer from the environment).

    Peers and routers open at once and keep trying their connect endpoints in the background;
    a client fails at once when nothing answers there. A client is therefore retried (with
    back-off) for ``wait_s`` seconds, ``on_wait`` told once why, before
    :class:`BusUnavailableError` says what to start.
    """
    config = config or BusConfig.from_env()
    deadline = time.monotonic() + wait_s
    delay, told = 0.25, False
    while True:
        try:
            return zenoh.open(config.to_zenoh())
        except zenoh.ZError as exc:
            if config.mode != "client":
                raise
            left = deadline - time.monotonic()
            if left <= 0:
                where = ", ".join(config.connect) or "(no --zenoh-connect endpoint given)"
                raise BusUnavailableError(
                    f"no Zenoh router or studio answered at {where} within {wait_s:g} s: start "
                    "it first (`avstudio bus router --listen ENDPOINT`, the compose `zenoh` "
                    f"service, or `avstudio serve`) or fix the connect endpoint ({exc})"
                ) from None
            if on_wait is not None and not told:
                on_wait(f"waiting up to {wait_s:g} s for Zenoh at {', '.join(config.connect)}")
                told = True
            time.sleep(min(delay, left))
            delay = min(2 * delay, 2.0)


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A TCP endpoint on a currently free port (tests, benchmarks)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return f"tcp/{host}:{s.getsockname()[1]}"


def episode_key(prefix: str, mode: str, episode_id: str) -> str:
    """``{prefix}/demos/{mode}/{id}``: where a finished episode is put."""
    return f"{prefix}/demos/{mode}/{episode_id}"


def review_key(prefix: str, episode_id: str) -> str:
    """``{prefix}/reviews/{id}``: where accept/reject decisions are put."""
    return f"{prefix}/reviews/{episode_id}"


def source_key(prefix: str, source: str) -> str:
    """``{prefix}/@demos/{source}``: a store's catch-up endpoints and liveliness token.

    ``@demos`` is a verbatim chunk, so ``{prefix}/**`` subscriptions never see this traffic.
    """
    return f"{prefix}/@demos/{source}"
