"""Fixtures shared across suites: the closed loop's two real processes (closed_loop_support)."""

from __future__ import annotations

import pytest

from demos_store.bus import free_endpoint
from tests.closed_loop_support import StudioProcess, TrainerProcess


@pytest.fixture
def closed_loop(tmp_path):
    """(studio, trainer): `avstudio serve` listening on a free loopback Zenoh endpoint and
    `avstudio trainer-service` connected to it with the studio's trainer credentials, each with
    its own data folder; stopped after."""
    endpoint = free_endpoint()
    studio = StudioProcess(tmp_path / "studio", endpoint)
    try:
        trainer = TrainerProcess(
            tmp_path / "trainer", endpoint, studio.credentials / "trainer.json"
        )
    except BaseException:
        studio.stop()
        raise
    try:
        yield studio, trainer
    finally:
        trainer.stop()
        studio.stop()
