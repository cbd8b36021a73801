"""The reference rows score the demonstrator that recorded the demos (`--demo-grasp`)."""

from __future__ import annotations

import pytest

from trainer.scoring import score_references

pytest.importorskip("twin")
pytestmark = pytest.mark.slow  # v2 fresh fills settled for 8 test scenes, twice


def test_the_reference_demonstrator_grasps_as_the_demos_were_recorded():
    held = score_references("avstudio/BinPicking-v2", {}, 8)["demonstrator"]
    observed = score_references("avstudio/BinPicking-v2", {}, 8, choose_held=False)
    observed = observed["demonstrator"]
    assert held.seeds == observed.seeds  # the same test scenes
    # the observed grasp (the env's goal) collides inside the window in some of them
    assert held.successes > observed.successes
    assert [e.length for e in held.episodes] != [e.length for e in observed.episodes]
