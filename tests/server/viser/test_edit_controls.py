"""The viser tab's "Fix the take" folder through viser's own protocol, on a real studio."""

from __future__ import annotations

from viser import _messages as m

from tests.polling import wait_for
from tests.server.viser.test_viser import frontend  # noqa: F401  (the served studio)


def _set_number(client, label: str, value: int) -> None:
    msg = client.wait_for(
        lambda x: x["type"] == "GuiNumberMessage" and x["props"]["label"] == label
    )
    client.send(m.GuiUpdateMessage(uuid=msg["uuid"], updates={"value": value}))


def test_undo_and_trim_buttons_edit_the_take(studio, frontend):  # noqa: F811
    session = studio.create_session(mode="vr", operator="ann", input_device="keyboard", seed=2)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        undo = client.wait_for(
            lambda x: x["type"] == "GuiButtonMessage" and x["props"]["label"] == "Undo steps"
        )
        assert undo["props"]["disabled"]  # nothing to undo while idle
        client.wait_for(  # the page says where a gamepad can drive this session
            lambda x: (
                x["type"] == "GuiMarkdownMessage"
                and f"/xr.html?session={session.id}" in x["props"].get("_markdown", "")
            )
        )
        mark = client.mark()
        session.recording_command("start")
        for key in ("U", "I", "J", "U", "N"):
            session.submit_key(key).result(30)
        client.wait_for(  # recording with steps: the button comes on
            lambda x: (
                x["type"] == "GuiUpdateMessage"
                and x["uuid"] == undo["uuid"]
                and x["updates"].get("disabled") is False
            ),
            start=mark,
        )
        _set_number(client, "Steps to undo", 2)  # handled before the click: one socket, in order
        client.click("Undo steps")
        wait_for(lambda: session.state()["recorded_steps"] == 3, what="the undo")
        after_three = session.state()
        assert after_three["step"] == 3

        session.recording_command("stop")
        first = session.state()["last_episode_id"]
        _set_number(client, "Keep from step", 1)
        _set_number(client, "Keep up to step", 3)
        client.click("Trim take")
        trimmed = wait_for(
            lambda: (lambda s: s if s["last_episode_id"] != first else None)(session.state()),
            what="the trim",
        )
        assert studio.store.get(trimmed["last_episode_id"]).n_steps == 2
    finally:
        client.close()
