"""Real studios on real SQLite stores in tmp dirs; the app through a real ASGI client."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.core.defaults import seed_defaults
from server.core.studio import Studio, StudioConfig
from server.web.app import create_app

ENV = {"pool_size": 2}  # two fills: sessions start fast (fills are cached on disk)


def make_studio(data_dir: Path, **config) -> Studio:
    config.setdefault("viser_port", None)
    config.setdefault("env_options", ENV)
    config.setdefault("token", "test-token")
    return Studio(StudioConfig(data_dir=data_dir, **config))


@pytest.fixture
def studio(tmp_path: Path) -> Iterator[Studio]:
    s = make_studio(tmp_path / "data")
    yield s
    s.close()


@pytest.fixture
def seeded(studio: Studio) -> dict[str, str]:
    """The first-start defaults: a VR scene and the example fault."""
    return seed_defaults(studio)


@pytest.fixture
def client(studio: Studio) -> Iterator[TestClient]:
    with TestClient(create_app(studio)) as c:
        yield c


@pytest.fixture
def auth(studio: Studio) -> dict[str, str]:
    return {"Authorization": f"Bearer {studio.token}"}
