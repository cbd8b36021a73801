"""An XR socket keeps a tab-owned session alive while connected; once it goes, the grace runs."""

from __future__ import annotations

from tests.polling import wait_for


def test_an_xr_socket_attaches_while_connected(client, studio):
    session = studio.create_session(mode="vr", operator="ana", close_with_tab=True)
    assert studio.tabs.clients(session.id) == 0
    with client.websocket_connect(f"/api/sessions/{session.id}/xr?token=test-token") as ws:
        assert ws.receive_json()["type"] == "state"  # the socket is up and attached
        assert studio.tabs.clients(session.id) == 1
        view = client.get(
            f"/api/sessions/{session.id}", headers={"Authorization": "Bearer test-token"}
        ).json()
        assert (view["clients"], view["close_with_tab"]) == (1, True)
    wait_for(lambda: studio.tabs.clients(session.id) == 0, 30.0, 0.05, "the socket to detach")
    assert session.id in studio.sessions  # closed by the sweep after the grace, not at once
