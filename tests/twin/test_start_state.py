"""The Starting State: where the TCP starts, how the target is drawn (real fills)."""

from __future__ import annotations

import numpy as np
import pytest

import twin
from twin.rotations import quat_to_mat
from twin.start_state import START_BOX, draw_target, draw_tcp_start, target_candidates


def test_the_tcp_starts_in_the_box_pointing_down():
    rng = np.random.default_rng(0)
    for _ in range(50):
        position, wxyz = draw_tcp_start(rng)
        assert all(lo <= v <= hi for v, (lo, hi) in zip(position, START_BOX, strict=True))
        assert quat_to_mat(wxyz)[:, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)


def test_the_target_is_one_of_the_most_accessible_parts_or_a_given_slot():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    fill = env.pool.get(0)
    best = target_candidates(fill, "accessible")
    assert set(best) <= set(target_candidates(fill, "any"))
    rng = np.random.default_rng(1)
    assert {draw_target(rng, fill, "accessible", env.scene.n_parts) for _ in range(20)} <= set(best)
    slot = int(np.flatnonzero(fill.in_bin)[0])
    assert draw_target(rng, fill, "accessible", env.scene.n_parts, slot) == slot
    with pytest.raises(ValueError, match="not a part slot in the bin"):
        draw_target(rng, fill, "accessible", env.scene.n_parts, env.scene.n_parts)
