"""The desktop 3D client driven by a gamepad, a 3D mouse and held keys; undo and trim in the UI.

The gamepad is a synthetic one: an init script replaces ``navigator.getGamepads`` with a pad
object of the Gamepad API's shape (id, mapping "standard", axes, buttons) that the test moves,
so the page runs its real polling, mapping, virtual controller and teleop socket.
"""

from __future__ import annotations

import pytest
from playwright.sync_api import Page, expect

from tests.e2e.pages import open_studio

pytestmark = pytest.mark.e2e

SYNTHETIC_PADS = """
(() => {
  const button = () => ({ pressed: false, touched: false, value: 0 });
  const pads = {
    gamepad: { id: "Synthetic pad (STANDARD GAMEPAD)", index: 0, connected: true,
      mapping: "standard", timestamp: 0, axes: [0, 0, 0, 0],
      buttons: Array.from({ length: 17 }, button) },
    spacemouse: { id: "3Dconnexion SpaceMouse (synthetic)", index: 1, connected: true,
      mapping: "", timestamp: 0, axes: [0, 0, 0, 0, 0, 0],
      buttons: Array.from({ length: 2 }, button) },
  };
  let plugged = [];
  window.__pads = {
    plug(name) { plugged = [pads[name]]; },
    axes(name, values) { pads[name].axes = values; pads[name].timestamp += 1; },
    press(name, i, down) {
      pads[name].buttons[i] = { pressed: down, touched: down, value: down ? 1 : 0 };
      pads[name].timestamp += 1;
    },
  };
  Object.defineProperty(Navigator.prototype, "getGamepads", {
    configurable: true, value: () => [...plugged, null, null, null].slice(0, 4),
  });
})();
"""


def _new_session(studio) -> str:
    # a fixed scene: its TCP starts at y = 1.9 cm, so 8 cm in +y stays inside the bin (half
    # width 13.25 cm); a random start beyond 5.25 cm could never get there (the CI flake)
    body = {"mode": "vr", "operator": "pad-e2e", "input_device": "keyboard", "seed": 2}
    return studio.post("/api/sessions", body)["id"]


def _open(context, studio, sid: str) -> Page:
    context.add_init_script(SYNTHETIC_PADS)
    page = open_studio(context, studio, f"/xr.html?session={sid}")
    page.wait_for_function("window.avstudioXR && window.avstudioXR.ready")
    return page


def _tcp(studio, sid: str) -> list[float]:
    return studio.session(sid)["state"]["tcp"]["position"]


def _press(page: Page, name: str, button: int) -> None:
    """Press and release a pad button, each seen by at least one of the page's polls."""
    for down in (True, False):
        frames = page.evaluate("window.avstudioXR.drive.frames")
        page.evaluate(f"window.__pads.press('{name}', {button}, {str(down).lower()})")
        page.wait_for_function(f"window.avstudioXR.drive.frames > {frames + 1}")


def test_a_gamepad_records_moves_and_the_take_is_undone_and_trimmed(studio, context):
    sid = _new_session(studio)
    page = _open(context, studio, sid)
    page.evaluate("window.__pads.plug('gamepad')")
    expect(page.locator("#drive-pad")).to_contain_text("gamepad: Synthetic pad")
    page.locator("#drive-speed").fill("1")
    expect(page.locator("#drive-speed-value")).to_have_text("100 %")

    _press(page, "gamepad", 0)  # A: start recording (the scene goes back to its start)
    studio.wait_for("recording", lambda: studio.session(sid)["state"]["recording"] == "recording")
    expect(page.locator("#drive-record")).to_have_text("Stop")
    y0 = _tcp(studio, sid)[1]
    assert y0 < 0.05, f"seed 2 should start the TCP near the middle, not at y = {y0:.3f} m"
    page.evaluate("window.__pads.axes('gamepad', [0, -1, 0, 0])")  # left stick forward: +y
    studio.wait_for("the TCP to move 8 cm in +y", lambda: _tcp(studio, sid)[1] > y0 + 0.08)
    page.evaluate("window.__pads.axes('gamepad', [0, 0, 0, 0])")
    page.wait_for_function("!window.avstudioXR.drive.moving")
    assert page.evaluate("window.avstudioXR.drive.device") == "gamepad"

    before = studio.session(sid)["state"]["recorded_steps"]
    assert before >= 8  # at most 1 cm a step
    page.locator("#drive-undo-steps").fill("3")
    with page.expect_response(lambda r: r.url.endswith("/recording/undo")) as undone:
        page.locator("#drive-undo").click()
    after = undone.value.json()["state"]
    assert after["recorded_steps"] <= before - 3  # steps in flight at the click were undone too
    assert after["step"] == after["recorded_steps"]  # the twin went back with the recording

    _press(page, "gamepad", 0)  # A again: stop, the take is stored pending
    studio.wait_for("review", lambda: studio.session(sid)["state"]["recording"] == "review")
    state = studio.session(sid)["state"]
    steps, first = state["recorded_steps"], state["last_episode_id"]
    assert steps == after["recorded_steps"] and steps >= 5
    expect(page.locator("#drive-trim-end")).to_have_value(str(steps))
    page.locator("#drive-trim-start").fill("1")
    page.locator("#drive-trim-end").fill(str(steps + 5))  # past the take: refused, said why
    page.locator("#drive-trim").click()
    expect(page.locator(".toast.error")).to_contain_text(f"the take has {steps} steps")
    page.locator("#drive-trim-end").fill(str(steps - 1))
    page.locator("#drive-trim").click()
    trimmed = studio.wait_for(
        "the trimmed take",
        lambda: (lambda s: s["last_episode_id"] if s["last_episode_id"] != first else None)(
            studio.session(sid)["state"]
        ),
    )
    page.locator("#drive-accept").click()
    studio.wait_for("accepted", lambda: studio.get(f"/api/demos/{trimmed}")["status"] == "accepted")
    demo = studio.get(f"/api/demos/{trimmed}")
    assert demo["n_steps"] == steps - 2 and demo["input_device"] == "gamepad"
    with studio.store() as store:
        assert store.get(trimmed).extra["trimmed"] == {
            "from": first, "start": 1, "end": steps - 1, "steps": steps,
        }  # fmt: skip
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)


def test_a_spacemouse_and_held_keys_move_the_tcp(studio, context):
    sid = _new_session(studio)
    page = _open(context, studio, sid)
    page.evaluate("window.__pads.plug('spacemouse')")
    expect(page.locator("#drive-pad")).to_contain_text("spacemouse: 3Dconnexion")
    z0 = _tcp(studio, sid)[2]
    page.evaluate("window.__pads.axes('spacemouse', [0, 0, -1, 0, 0, 0])")  # cap lifted: up
    studio.wait_for("the TCP to rise 3 cm", lambda: _tcp(studio, sid)[2] > z0 + 0.03)
    page.evaluate("window.__pads.axes('spacemouse', [0, 0, 0, 0, 0, 0])")
    page.wait_for_function("!window.avstudioXR.drive.moving")

    x0 = _tcp(studio, sid)[0]
    page.locator("canvas").click()  # focus the page, as an operator would
    page.keyboard.down("i")  # held: +x until released (Playwright sends one key-down)
    studio.wait_for("the TCP to move 3 cm in +x", lambda: _tcp(studio, sid)[0] > x0 + 0.03)
    page.keyboard.up("i")
    page.wait_for_function("!window.avstudioXR.drive.moving")
    assert page.evaluate("window.avstudioXR.drive.device") == "keyboard"
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)
