"""A protocol-level viser client (tests, benchmarks): what the page does, over the WebSocket.

viser's wire format (1.1.1): the client sends plain msgpack of a message dict (with its
``type``); the server sends batches as ``[u64 msgpack size][u64 zstd size][zstd msgpack]``
followed by 8-byte-aligned raw buffers that numpy arrays in the messages point at. This
client decodes both, opens the socket a page at ``?session=ID`` opens (``/viser/s/ID`` through
the relay; the relay's session header when it speaks to viser itself), and lets tests trigger
hotkeys and buttons.
"""

from __future__ import annotations

import threading
import time
import urllib.parse
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np
import viser
import zstandard
from viser import _messages as m
from websockets.sync.client import connect

from server.core.relay import SESSION_HEADER


def decode_batch(raw: bytes) -> list[dict[str, Any]]:
    """The messages of one server frame, numpy placeholders replaced by arrays."""
    n_inner = int.from_bytes(raw[0:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n_comp], max_output_size=n_inner)
    payload = msgspec.msgpack.decode(inner)
    buffers, offset = [], 16 + n_comp
    for length in payload.get("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8
        buffers.append(memoryview(raw)[offset : offset + length])
        offset += length

    def resolve(value: Any) -> Any:
        if isinstance(value, dict):
            if "__binary_index" in value and "dtype" in value:
                return np.frombuffer(buffers[value["__binary_index"]], dtype=value["dtype"])
            return {k: resolve(v) for k, v in value.items()}
        if isinstance(value, list):
            return [resolve(v) for v in value]
        return value

    return [resolve(msg) for msg in payload["messages"]]


class ViserProtocolClient:
    def __init__(
        self,
        port: int,
        search: str = "",
        host: str = "127.0.0.1",
        *,
        path: str = "",
        headers: dict[str, str] | None = None,
        scheme: str = "ws",
        timeout: float = 10.0,
    ) -> None:
        """``path="/viser"`` and ``headers`` (``Cookie``, ``Origin``) speak through the studio's
        proxy on the API port (server.web.viser_proxy); the defaults speak to viser itself.
        ``search`` is the page's query (``?session=ID``); ``timeout`` is `wait_for`'s default
        and the opening handshake's limit."""
        self.search, self.timeout = search, timeout
        session = urllib.parse.parse_qs(search.lstrip("?")).get("session", [None])[0]
        if session and path:
            path = f"{path}/s/{session}"  # where the page at /viser/s/ID/ opens its socket
        elif session:
            headers = {**(headers or {}), SESSION_HEADER: session}  # what the relay adds
        self.ws = connect(
            f"{scheme}://{host}:{port}{path}",
            subprotocols=[f"viser-v{viser.__version__}"],
            additional_headers=headers,
            max_size=None,
            compression=None,
            open_timeout=timeout,  # websockets' own 10 s is too short on a loaded machine
        )
        self.messages: list[dict[str, Any]] = []
        self.frames = 0
        self.bytes = 0
        self._cond = threading.Condition()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.send(
            m.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(0.5, 0.5, 0.5),
                fov=1.0,
                near=0.01,
                far=100.0,
                image_height=480,
                image_width=640,
                look_at=(0.0, 0.0, 0.0),
                up_direction=(0.0, 0.0, 1.0),
            )
        )

    def send(self, message: m.Message) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def _read(self) -> None:
        try:
            for raw in self.ws:
                batch = decode_batch(raw)
                with self._cond:
                    self.frames += 1
                    self.bytes += len(raw)
                    self.messages.extend(batch)
                    self._cond.notify_all()
        except Exception:
            pass
        finally:
            with self._cond:
                self._closed = True
                self._cond.notify_all()

    def wait_for(
        self,
        predicate: Callable[[dict[str, Any]], bool],
        timeout: float | None = None,
        start: int = 0,
    ) -> dict[str, Any]:
        """The first message (from index ``start``) matching ``predicate``."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        seen = start
        with self._cond:
            while True:
                for msg in self.messages[seen:]:
                    if predicate(msg):
                        return msg
                seen = len(self.messages)
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    raise TimeoutError(f"no matching viser message within {timeout} s")
                self._cond.wait(left)

    def mark(self) -> int:
        with self._cond:
            return len(self.messages)

    def command_uuid(self, hotkey: str) -> str:
        msg = self.wait_for(
            lambda x: x["type"] == "RegisterCommandMessage" and x["props"]["hotkey"] == hotkey
        )
        return msg["uuid"]

    def press(self, hotkey: str) -> None:
        """What the page sends when the hotkey goes down."""
        self.send(m.CommandTriggerMessage(uuid=self.command_uuid(hotkey)))

    def button_uuid(self, label: str) -> str:
        msg = self.wait_for(
            lambda x: x["type"] == "GuiButtonMessage" and x["props"]["label"] == label
        )
        return msg["uuid"]

    def click(self, label: str) -> None:
        self.send(m.GuiUpdateMessage(uuid=self.button_uuid(label), updates={"value": True}))

    def close(self) -> None:
        self.ws.close()
        self._reader.join(timeout=5)
