"""Shared set-up of the twin tests: small scenes keep fills fast; no cache writes to $HOME."""

import pytest

import twin


@pytest.fixture(autouse=True)
def _no_home_cache(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("AVSTUDIO_CACHE", str(tmp_path_factory.getbasetemp() / "avcache"))


@pytest.fixture
def env():
    """The default scene (10 shifting rods) in memory only."""
    return twin.BinPickingEnv(fill_cache_dir=None, pool_size=8)


@pytest.fixture
def sparse_env():
    """A nearly empty bin: one rod, so the floor and walls are easy to reach on purpose."""
    return twin.BinPickingEnv(fill_cache_dir=None, pool_size=2, parts="shifting_rod:1")
