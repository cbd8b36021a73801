"""The credential checks that are plain functions: the viser cookie, WebSocket Origins."""

from __future__ import annotations

import pytest

from server.web.auth import origin_ok, viser_cookie_name, viser_cookie_ok, viser_cookie_value


@pytest.mark.parametrize(
    ("origin", "scheme", "host", "also", "ok"),
    [
        (None, "ws", "127.0.0.1:8000", (), True),  # not a browser: judged by its credential
        ("http://127.0.0.1:8000", "ws", "127.0.0.1:8000", (), True),
        ("HTTP://LOCALHOST:8000/", "ws", "localhost:8000", (), True),
        ("https://studio.lan", "wss", "studio.lan:443", (), True),  # default port either way
        ("http://localhost:8000", "ws", "127.0.0.1:8000", (), False),  # another origin
        ("http://127.0.0.1:8001", "ws", "127.0.0.1:8000", (), False),  # same site, other port
        ("http://evil.example", "ws", "127.0.0.1:8000", (), False),
        ("null", "ws", "127.0.0.1:8000", (), False),  # sandboxed frame, file:// page
        ("http://127.0.0.1:8000", "wss", "127.0.0.1:8000", (), False),  # the page was not TLS
        ("http://evil.example", "ws", None, (), False),
        # behind a proxy that rewrites Host: the studio's public URL is its origin too
        ("https://studio.example", "ws", "10.0.0.2:8000", ("https://studio.example",), True),
    ],
)
def test_a_websocket_origin_must_be_the_studios_own(origin, scheme, host, also, ok):
    assert origin_ok(origin, scheme, host, also) is ok


def test_the_viser_cookie_is_an_hmac_of_the_token_not_the_token():
    value = viser_cookie_value("secret-token")
    assert "secret-token" not in value and len(value) == 64
    assert viser_cookie_ok(value, "secret-token")
    assert not viser_cookie_ok(value, "another-token")  # a new token revokes old cookies
    assert not viser_cookie_ok(None, "secret-token")
    assert not viser_cookie_ok("secret-token", "secret-token")
    assert viser_cookie_name(8000) != viser_cookie_name(8001)  # cookies ignore ports
