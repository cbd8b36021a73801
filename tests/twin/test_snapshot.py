import numpy as np
import pytest

import twin
from twin.snapshot import Snapshot, SnapshotError


def test_snapshot_round_trip_gives_the_same_state_and_outcome(tmp_path):
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=4)
    env.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(7):
        env.step(rng.uniform(-0.5, 0.5, 6))
    before = env._observe()
    path = env.snapshot().save(tmp_path / "scene.npz")
    actions = rng.uniform(-1, 1, (60, 6))
    expected = [env.step(a) for a in actions]

    other = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, pool_seed=77)
    obs, _ = other.reset(options={"snapshot": Snapshot.load(path)})
    assert np.array_equal(obs, before)
    for a, (e_obs, e_rew, e_term, e_trunc, e_info) in zip(actions, expected, strict=True):
        o, r, te, tr, info = other.step(a)
        assert np.array_equal(o, e_obs) and r == e_rew and (te, tr) == (e_term, e_trunc)
        assert info == e_info
        if te or tr:
            break


def test_snapshot_carries_extra_arrays_and_meta():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1)
    env.reset(seed=0)
    snap = env.snapshot()
    snap.meta["source"] = "test"
    snap.arrays["points"] = np.arange(12, dtype=np.float32).reshape(4, 3)
    back = Snapshot.from_bytes(snap.to_bytes())
    assert back.meta == {"source": "test"}
    assert np.array_equal(back.arrays["points"], snap.arrays["points"])
    assert np.array_equal(back.mj_state, snap.mj_state)


def test_snapshot_refuses_garbage_and_another_scene(tmp_path):
    with pytest.raises(SnapshotError, match="not a twin snapshot"):
        Snapshot.from_bytes(b"definitely not an npz")
    with pytest.raises(SnapshotError, match="not found"):
        Snapshot.load(tmp_path / "nope.npz")
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1)
    env.reset(seed=0)
    snap = env.snapshot()
    brackets = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="l_bracket:3")
    with pytest.raises(SnapshotError, match="make the env with the snapshot's scene"):
        brackets.reset(options={"snapshot": snap})
