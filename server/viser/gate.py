"""Only the studio's own relay may use the loopback viser port.

viser listens on 127.0.0.1, but every local process (any user of the machine) can reach
loopback. So the relay (`server.web.viser_proxy`) sends a secret made at start, held only in the
studio's memory, as the ``X-AVStudio-Relay`` header; a viser client whose upgrade request lacks
it is closed (4401) when it connects, before it is bound to a session or given a GUI. viser's
share tunnel (``ShareUrlRequest``, a public URL for the viser port) is switched off, so no
client can expose the internal port to the internet.

The relay also names the session a tab asked for (``/viser/s/ID/``) in the
``X-AVStudio-Session`` header of its upgrade request, so binding a tab needs nothing from the
page itself (`session_asked`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import urllib.parse
from typing import Any, NamedTuple

import viser
from viser import _messages as viser_messages

from server.core.relay import OPERATOR_HEADER, RELAY_HEADER, SESSION_HEADER

log = logging.getLogger("avstudio.viser")
REFUSED = "connect through the studio's /viser/ page (it needs the token)"


def new_relay_secret() -> str:
    return secrets.token_urlsafe(32)


class _Internals(NamedTuple):
    websock: Any  # viser.infra.WebsockServer (its handler registry is public)
    connections: dict[int, Any]  # client id -> its WebsockClientConnection (``.request``)
    loop: asyncio.AbstractEventLoop | None  # the loop the connections live on


def _internals(server: viser.ViserServer) -> _Internals:
    """viser's WebSocket server behind `server`: the one place this studio reaches into viser.

    viser (1.1) has no public API for what the gate needs: the upgrade request's headers of a
    client's connection, closing a client with a code, or removing the share-tunnel handlers
    (`ViserServer.request_share_url` is public, switching it off for clients is not). So the
    gate uses viser's private ``_websock_server`` here, and only here; a viser upgrade that
    renames it fails the viser tests (tests/server/viser, tests/security/test_viser_auth.py).
    """
    websock = server._websock_server
    return _Internals(websock, websock._live_connections, websock._background_event_loop)


def disable_share_tunnel(server: viser.ViserServer) -> None:
    """No ``ShareUrlRequest`` handler: a client cannot open a public tunnel to this port."""
    websock = _internals(server).websock
    for message in (viser_messages.ShareUrlRequest, viser_messages.ShareUrlDisconnect):
        with contextlib.suppress(AssertionError, KeyError):  # not registered: nothing to do
            websock.unregister_handler(message)


def _connection(server: viser.ViserServer, client: viser.ClientHandle):
    return _internals(server).connections.get(client.client_id)


def from_relay(server: viser.ViserServer, client: viser.ClientHandle, secret: str) -> bool:
    """Did this client's WebSocket come through the studio's relay (the secret header)?"""
    connection = _connection(server, client)
    if connection is None or connection.request is None:
        return False
    given = connection.request.headers.get(RELAY_HEADER)
    return given is not None and secrets.compare_digest(given.encode(), secret.encode())


def session_asked(server: viser.ViserServer, client: viser.ClientHandle) -> str | None:
    """The session id the relay passed for this client's tab (None: a tab without one)."""
    connection = _connection(server, client)
    if connection is None or connection.request is None:
        return None
    return connection.request.headers.get(SESSION_HEADER) or None


def operator_named(server: viser.ViserServer, client: viser.ClientHandle) -> str | None:
    """The operator this browser signed in as (``POST /api/login``), passed by the relay."""
    connection = _connection(server, client)
    if connection is None or connection.request is None:
        return None
    value = connection.request.headers.get(OPERATOR_HEADER)
    return urllib.parse.unquote(value) if value else None  # the relay URL-quotes it


def refuse(server: viser.ViserServer, client: viser.ClientHandle) -> None:
    """Close a client that did not come through the relay (from a viser callback thread)."""
    connection = _connection(server, client)
    loop = _internals(server).loop
    log.warning(
        "refused a viser client that bypassed the studio's relay (client %s)", client.client_id
    )
    if connection is not None and loop is not None:
        asyncio.run_coroutine_threadsafe(connection.close(4401, REFUSED), loop)
