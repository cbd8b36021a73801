"""Zenoh session configuration: explicit loopback endpoints, multicast scouting off by default.

Multicast scouting is off because a studio on a shared network must not pick up (or leak to)
another team's sessions; peers meet only on the endpoints you name. The defaults let a server
listen on ``tcp/127.0.0.1:7447`` and a trainer on the same host connect to it; put a ``zenohd``
(or a Python router session) in between for several hosts.

Environment overrides (all optional): ``AVSTUDIO_ZENOH_MODE``, ``AVSTUDIO_ZENOH_LISTEN`` and
``AVSTUDIO_ZENOH_CONNECT`` (comma-separated endpoints), ``AVSTUDIO_ZENOH_MULTICAST`` (1/0),
``AVSTUDIO_ZENOH_PREFIX``; :func:`resolve_bus` merges them with the CLI flags for every command.

Authentication is Zenoh's own (``demos_store.credentials`` makes the logins): a session with a
``login`` proves itself with user/password to whatever it connects to; a session that listens
with a ``dictionary_file`` admits only the users in it and applies the access control of
``demos_store.bus_acl`` to each of them.
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import zenoh

from demos_store.bus_acl import access_control
from demos_store.credentials import Login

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
    login: Login | None = None  # user/password this session presents when it connects
    dictionary_file: str | None = None  # who may connect when it listens (+ access control)

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"Zenoh mode must be peer, client or router, not {self.mode!r}")
        check_prefix(self.prefix)

    @classmethod
    def from_env(cls) -> BusConfig:
        """What the ``AVSTUDIO_ZENOH_*`` variables alone say (:func:`resolve_bus`, no flags)."""
        return resolve_bus() or cls()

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
        usrpwd: dict[str, str] = {}
        if self.login is not None:
            usrpwd |= {"user": self.login.user, "password": self.login.password}
        if self.authenticates:
            usrpwd["dictionary_file"] = str(self.dictionary_file)
            config["access_control"] = access_control(self.prefix)
        if usrpwd:
            config["transport"] = {"auth": {"usrpwd": usrpwd}}
        return config

    @property
    def authenticates(self) -> bool:
        """Whether it listens and admits only the users of its dictionary."""
        return self.dictionary_file is not None and self.mode != "client"

    def to_zenoh(self) -> zenoh.Config:
        return zenoh.Config.from_json5(json.dumps(self.to_json()))


def split_endpoints(values: list[str] | str | None) -> list[str] | None:
    """Repeated and/or comma-separated endpoints as one list (None stays None)."""
    if values is None:
        return None
    values = [values] if isinstance(values, str) else values
    return [e.strip() for v in values for e in v.split(",") if e.strip()]


def resolve_bus(
    *,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    mode: str | None = None,
    prefix: str | None = None,
    login: Login | None = None,
    dictionary_file: str | None = None,
    default_listen: tuple[str, ...] = (),
    allow_router: bool = False,
    env: Mapping[str, str] | None = None,
) -> BusConfig | None:
    """The bus settings of a command: its flags over ``AVSTUDIO_ZENOH_*`` over the defaults.

    One set of rules for `avstudio serve` and `avstudio trainer-service`: listen ``off`` means
    no bus (None); the mode defaults to client when endpoints to connect to are given and none
    to listen on, else peer; a peer listens on `default_listen` unless told; a client listens on
    nothing and needs a connect endpoint. A session that would listen with a `login` but no
    `dictionary_file` is refused: it would admit anyone. Raises ValueError with a line to show.
    """
    env = os.environ if env is None else env
    listen = split_endpoints(listen if listen is not None else env.get("AVSTUDIO_ZENOH_LISTEN"))
    if listen is not None and [v.lower() for v in listen] == ["off"]:
        return None
    connect = split_endpoints(connect if connect is not None else env.get("AVSTUDIO_ZENOH_CONNECT"))
    connect = connect or []
    mode = (
        mode or env.get("AVSTUDIO_ZENOH_MODE") or ("client" if connect and not listen else "peer")
    )
    if mode == "router" and not allow_router:
        raise ValueError(
            "this command runs a peer or a client; for a router use `avstudio bus router`"
        )
    if listen is None:
        listen = list(default_listen) if mode != "client" else []
    if mode == "client" and listen:
        raise ValueError("a Zenoh client does not listen: drop --zenoh-listen or use peer mode")
    if mode == "client" and not connect:
        raise ValueError("a Zenoh client needs --zenoh-connect (a router's or studio's endpoint)")
    if mode != "client" and login is not None and dictionary_file is None:
        raise ValueError(
            f"a Zenoh {mode} listens, and without a users dictionary it would admit anyone: "
            "run it as a client (--zenoh-mode client --zenoh-connect ENDPOINT)"
        )
    multicast = env.get("AVSTUDIO_ZENOH_MULTICAST")
    return BusConfig(
        mode=mode,
        listen=listen,
        connect=connect,
        multicast=multicast is not None and multicast.strip().lower() in ("1", "true", "yes"),
        prefix=prefix or env.get("AVSTUDIO_ZENOH_PREFIX") or DEFAULT_PREFIX,
        login=login,
        dictionary_file=dictionary_file,
    )


class BusUnavailableError(ConnectionError):
    """A client session found nothing to connect to at its endpoints."""


class BusRefusedError(BusUnavailableError):
    """Something listens at the endpoint but refused the session: missing or wrong credentials."""


def _reachable(endpoint: str) -> bool:
    """Whether a TCP connection to a ``tcp/host:port`` endpoint opens (no Zenoh handshake)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.split("#")[0].rpartition(":")
    if proto != "tcp" or not port.isdigit():
        return False
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=1.0).close()
    except OSError:
        return False
    return True


def _refused(config: BusConfig, hint: str) -> BusRefusedError:
    where = ", ".join(config.connect)
    if config.login is None:
        why = "it admits only users with credentials"
    else:
        why = f"it refused user {config.login.user!r} (wrong password, or another dictionary)"
    return BusRefusedError(f"the Zenoh node at {where} refused this session: {why}; {hint}")


def open_session(
    config: BusConfig | None = None,
    *,
    wait_s: float = 0.0,
    on_wait: Callable[[str], None] | None = None,
    refused_hint: str = "check the credentials this session was given",
) -> zenoh.Session:
    """Open a session (default: a loopback peer from the environment).

    Peers and routers open at once and keep trying their connect endpoints in the background;
    a client fails at once when nothing answers there. A client is therefore retried (with
    back-off) for ``wait_s`` seconds, ``on_wait`` told once why, before
    :class:`BusUnavailableError` says what to start. When the endpoint does accept TCP but
    Zenoh refuses the session (authentication), :class:`BusRefusedError` says so at once,
    ending with `refused_hint` (which flag to give).
    """
    config = config or BusConfig.from_env()
    deadline = time.monotonic() + wait_s
    delay, told, refusals = 0.25, False, 0
    while True:
        try:
            return zenoh.open(config.to_zenoh())
        except zenoh.ZError as exc:
            if config.mode != "client":
                raise
            if any(_reachable(e) for e in config.connect):
                refusals += 1
                if refusals >= 2:  # it listens, so it is up: retrying will not help
                    raise _refused(config, refused_hint) from None
            left = deadline - time.monotonic()
            if left <= 0 and refusals:
                raise _refused(config, refused_hint) from None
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
