"""Shared fixtures of the trainer tests: expert demos on the tiny reach env, one torch thread."""

from __future__ import annotations

import pytest
import torch as th

from tests.trainer.reach_env import record_demos


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Small MLPs on shared cores: one thread is faster and keeps runs comparable."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="session")
def demos():
    """~60 scripted expert episodes on the reach env (a few hundred steps)."""
    return record_demos(60, seed=0)
