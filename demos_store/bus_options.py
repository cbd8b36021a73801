"""The Zenoh flags of every command that opens a bus session, declared once.

`avstudio serve` and `avstudio trainer-service` take the same ``--zenoh-*`` flags, resolved by
the same rules (:func:`demos_store.bus.resolve_bus`: flags over ``AVSTUDIO_ZENOH_*`` over the
defaults); these are their typer declarations, so the two cannot drift apart. What differs per
command (where a peer listens by default, whether a router is allowed) is said by the command
through :func:`listen_option` and :func:`mode_option`.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from demos_store.bus import CONNECT_WAIT_S

ZenohConnect = Annotated[
    list[str] | None,
    typer.Option(
        "--zenoh-connect",
        help="Zenoh endpoint(s) to connect to, e.g. a router's tcp/zenoh:7447 (repeat or "
        "comma-separate; default: AVSTUDIO_ZENOH_CONNECT).",
    ),
]
ZenohWait = Annotated[
    float,
    typer.Option(
        "--zenoh-wait", min=0, help="Seconds a client session waits for its Zenoh router."
    ),
]
DEFAULT_WAIT_S = CONNECT_WAIT_S


def listen_option(peer_default: str) -> Any:
    """``--zenoh-listen``; `peer_default` says where a peer listens when not told."""
    return typer.Option(
        "--zenoh-listen",
        help="Zenoh endpoint(s) to listen on (repeat or comma-separate; default: "
        f"AVSTUDIO_ZENOH_LISTEN, else {peer_default}).",
    )


def mode_option(modes: str) -> Any:
    """``--zenoh-mode``; `modes` names the modes the command runs in."""
    return typer.Option(
        "--zenoh-mode",
        help=f"{modes}; default: AVSTUDIO_ZENOH_MODE, else client when only --zenoh-connect "
        "is given, else peer.",
    )
