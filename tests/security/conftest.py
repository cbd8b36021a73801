"""A real `avstudio serve` for the attacks in this suite (tests/e2e/studio.py starts it).

Each test module gets its own studio (module scope: a start costs seconds), with its own data
directory and token; tests attack it as a local process without the token would, then check
that the studio is still healthy and that nothing was stored.
"""

from __future__ import annotations

import pytest

from tests.e2e.studio import Studio, start_studio, stop_studio


@pytest.fixture(scope="module")
def studio(tmp_path_factory) -> Studio:
    running = start_studio(tmp_path_factory.mktemp("security"), token="security-token")
    try:
        yield running
    finally:
        stop_studio(running)


def assert_healthy(studio: Studio) -> None:
    """The process is alive and answers its health check."""
    assert studio.process.poll() is None, f"the studio died:\n{studio.log_tail()}"
    res = studio.client.get("/api/health")
    assert res.status_code == 200, res.text
