"""The WebXR teleop socket: ``/api/sessions/{id}/xr?token=...`` (docs/api.md).

The client sends one ``pose`` message per XR frame (grip pose in XR ``local-floor``, squeeze
and trigger states). While squeeze is held the TCP follows the controller's motion since the
squeeze began (:class:`server.core.teleop.XrClutch`), servoed by the session's control loop within
the action limits; a rising trigger edge toggles recording (episodes labelled ``webxr``).
The desktop client sends the same messages from a virtual controller driven by a gamepad, a
3D mouse or held keys, naming its ``device`` (one of :data:`POSE_DEVICES`), which labels the
steps and the recording instead of ``webxr``.
The server answers every control tick that changed something with a ``state`` message that
echoes ``t`` of the newest pose the step applied (clients measure their latency with it).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool

from server.core.errors import StudioError
from server.core.session_events import SessionEvent
from server.core.teleop import TeleopError, XrClutch
from server.web.auth import token_ok, websocket_origin_ok
from server.web.errors import public_detail

router = APIRouter(tags=["xr"])
log = logging.getLogger("avstudio.xr")
MAX_MESSAGE = 64 * 1024
MAX_CLOSE_REASON = 123  # bytes: a close frame's payload is at most 125, 2 of them the code
POSE_DEVICES = ("webxr", "gamepad", "spacemouse", "keyboard")  # what a pose message may name


class XrMessageError(ValueError):
    pass


def parse_pose(raw: str) -> dict[str, Any]:
    """Validate one client message; XrMessageError says what is wrong."""
    if len(raw) > MAX_MESSAGE:
        raise XrMessageError(f"message over {MAX_MESSAGE} bytes")
    try:  # integers as floats: a 400-digit one is inf (refused below), not an OverflowError
        msg = json.loads(raw, parse_int=float)
    except ValueError:
        raise XrMessageError("not JSON") from None
    except RecursionError:
        raise XrMessageError("JSON nested too deeply") from None
    if not isinstance(msg, dict):
        raise XrMessageError("a message is a JSON object")
    kind = msg.get("type")
    if kind != "pose":
        raise XrMessageError(f"unknown message type {repr(kind)[:40]}: send type 'pose'")
    for name, n in (("position", 3), ("xyzw", 4)):
        value = msg.get(name)
        if (
            not isinstance(value, list)
            or len(value) != n
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(v) for v in value)
        ):
            raise XrMessageError(f"'{name}' must be {n} finite numbers")
    for name in ("squeeze", "trigger"):
        if not isinstance(msg.get(name, False), bool):
            raise XrMessageError(f"'{name}' must be true or false")
    if msg.get("device", "webxr") not in POSE_DEVICES:
        raise XrMessageError(f"'device' must be one of {', '.join(POSE_DEVICES)}")
    t = msg.get("t")
    if t is not None and (not isinstance(t, int | float) or not math.isfinite(t)):
        raise XrMessageError("'t' must be a finite number")
    return msg


def close_reason(text: str) -> str:
    """``text`` cut to what a close frame holds (123 bytes of UTF-8; longer fails the close)."""
    return text.encode()[:MAX_CLOSE_REASON].decode(errors="ignore")


@router.websocket("/sessions/{session_id}/xr")
async def xr_socket(websocket: WebSocket, session_id: str, token: str | None = None):
    studio = websocket.app.state.studio
    await websocket.accept()
    if not websocket_origin_ok(websocket):  # a page of another site, even with the token
        await websocket.close(code=4403, reason="Origin refused: open the XR page from the studio")
        return
    if not token_ok(token, studio.token):
        await websocket.close(code=4403, reason="missing or wrong token (?token=...)")
        return
    session = studio.sessions.get(session_id)
    if session is None:
        await websocket.close(code=4404, reason=close_reason(f"no session {session_id}"))
        return
    loop = asyncio.get_running_loop()
    outbox: asyncio.Queue = asyncio.Queue()

    def on_event(event: SessionEvent) -> None:
        if event.kind == "closed":
            loop.call_soon_threadsafe(outbox.put_nowait, None)
            return
        message = {"type": "state", "session": session.id, "state": event.state}
        if event.t is not None:
            message["t"] = event.t
        if event.detail:
            message["detail"] = event.detail
        loop.call_soon_threadsafe(outbox.put_nowait, message)

    remove = session.add_listener(on_event)
    detach = studio.tabs.attach(session.id)  # a tab-owned session lives while a client shows it

    async def sender() -> None:
        while True:
            message = await outbox.get()
            if message is None:
                await websocket.close(code=1001, reason="session closed")
                return
            await websocket.send_text(json.dumps(message))

    send_task = asyncio.create_task(sender())
    clutch = XrClutch()
    trigger_was = False
    await outbox.put({"type": "state", "session": session.id, "state": session.state()})
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            raw = message.get("text")
            try:
                if raw is None:
                    raise XrMessageError("binary frames are not read: send JSON text")
                msg = parse_pose(raw)
                trigger = bool(msg.get("trigger", False))
                device = msg.get("device", "webxr")
                if trigger and not trigger_was:
                    await run_in_threadpool(session.toggle_recording, device)
                trigger_was = trigger
                tcp_p, tcp_r = session.tcp_pose()
                was_engaged = clutch.engaged
                target = clutch.update(
                    msg["position"], msg["xyzw"], bool(msg.get("squeeze")), tcp_p, tcp_r
                )
                if target is not None:
                    session.set_target(*target, device, t_client=msg.get("t"))
                elif was_engaged:
                    session.clear_target()
            except (XrMessageError, TeleopError, StudioError) as exc:
                await outbox.put({"type": "error", "detail": public_detail(websocket, str(exc))})
            except Exception as exc:  # a bad message must never close the socket
                log.exception("xr socket of session %s: message failed", session.id)
                detail = f"the message failed ({type(exc).__name__}); the server log has details"
                await outbox.put({"type": "error", "detail": detail})
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        detach()
        remove()
        send_task.cancel()
