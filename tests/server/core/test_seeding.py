"""First-start seeding killed half way is completed on the next start (issue 17, item 8).

The seeding runs in its own process on a real store and is killed with SIGKILL at the moment
named: the victim process wraps the next seeding step so that it kills itself when that step
begins (the real code runs up to there). A new studio on the same data directory then holds
exactly one default scene, one example fault with its rollout, and nothing twice.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from server.core.defaults import (
    DEFAULT_SCENE_ID,
    EXAMPLE_FAULT_ID,
    EXAMPLE_ROLLOUT_ID,
    MARKER,
    SEEDING,
    seed_defaults,
)
from tests.polling import scaled
from tests.server.conftest import make_studio

REPO = Path(__file__).resolve().parents[3]
VICTIM = """
import os, signal, sys
from server.core import defaults
from tests.server.conftest import make_studio

def die(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGKILL)

studio = make_studio(sys.argv[1])
if sys.argv[2] == "before-fault":  # default scene stored, example not begun
    defaults._example_fault = die
else:  # example scene and rollout stored, the fault not yet reported
    studio.store.faults.report = die
defaults.seed_defaults(studio)
"""


def killed_seeding(data: Path, moment: str) -> None:
    result = subprocess.run(
        [sys.executable, "-c", VICTIM, str(data), moment],
        cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True,
        timeout=scaled(300),
    )  # fmt: skip
    assert result.returncode == -signal.SIGKILL, result.stderr.decode()[-2000:]
    assert (data / SEEDING).exists() and not (data / MARKER).exists()


def assert_seeded_once(data: Path) -> None:
    studio = make_studio(data)
    try:
        made = seed_defaults(studio)
        assert made["fault_id"] == EXAMPLE_FAULT_ID and made["scene_id"] == DEFAULT_SCENE_ID
        store = studio.store
        fault = store.faults.get(EXAMPLE_FAULT_ID)
        assert fault.status == "open" and fault.rollout_episode_id == EXAMPLE_ROLLOUT_ID
        assert [f.id for f in store.faults.list()] == [EXAMPLE_FAULT_ID]
        assert [r.id for r in store.list()] == [EXAMPLE_ROLLOUT_ID]  # the killed one is gone
        assert store.get(EXAMPLE_ROLLOUT_ID).scene_id == fault.scene_id
        assert sum(s["id"] == DEFAULT_SCENE_ID for s in store.list_scenes()) == 1
        assert (data / MARKER).exists() and not (data / SEEDING).exists()
        assert seed_defaults(studio) == {}  # done: never again
    finally:
        studio.close()


@pytest.mark.parametrize("moment", ["before-fault", "before-report"])
def test_a_seeding_killed_half_way_is_completed_on_the_next_start(tmp_path, moment):
    data = tmp_path / "data"
    killed_seeding(data, moment)
    assert_seeded_once(data)


def test_a_store_an_older_build_left_with_only_the_default_scene_gets_its_fault(tmp_path):
    """Before the `.seeding` marker a kill left just `default-vr` and no marker at all."""
    data = tmp_path / "data"
    killed_seeding(data, "before-fault")
    (data / SEEDING).unlink()
    assert_seeded_once(data)
