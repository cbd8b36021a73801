import numpy as np

from twin.fill import FillPool, settle_fill
from twin.klt import Klt
from twin.scene import Scene, SceneConfig


def test_fill_settles_parts_in_the_bin_and_is_deterministic():
    scene = Scene()
    a = settle_fill(scene, seed=11)
    b = settle_fill(scene, seed=11)
    c = settle_fill(scene, seed=12)
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.graspable, b.graspable)
    assert not np.allclose(a.qpos, c.qpos)
    hx, hy = scene.config.carrier.half_inner
    inside = a.qpos[a.in_bin]
    assert a.in_bin.sum() >= 8
    assert (np.abs(inside[:, 0]) < hx).all() and (np.abs(inside[:, 1]) < hy).all()
    assert (inside[:, 2] > 0).all() and (inside[:, 2] < 0.1).all()  # resting, not floating
    assert a.settle_time < 4.0  # came to rest before the time limit
    assert a.graspable.any() and not (a.graspable & ~a.in_bin).any()


def test_parts_that_leave_the_bin_are_parked_far_away():
    small = Klt("tray", 0.12, 0.10, 0.03, 0.16, 0.14, 0.01)  # rods are longer than this tray
    scene = Scene(SceneConfig(parts=("shifting_rod",) * 6, carrier=small))
    fill = settle_fill(scene, seed=3)
    out = ~fill.in_bin
    assert out.any()
    assert (fill.qpos[out, 0] >= 5.0).all()


def test_pool_is_seeded_and_cached_on_disk(tmp_path):
    scene = Scene(SceneConfig(parts=("shifting_rod",) * 4))
    pool = FillPool(scene, size=3, seed=5, cache_dir=tmp_path)
    first = pool.get(1)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    again = FillPool(scene, size=3, seed=5, cache_dir=tmp_path).get(1)  # read back from disk
    assert np.array_equal(first.qpos, again.qpos)
    assert np.array_equal(first.clearance, again.clearance)
    assert np.array_equal(first.grasp, again.grasp)
    # a fill on disk is used as it is, not settled again (a settle costs ~0.2 s per env)
    path = next(tmp_path.glob("*.npz"))
    with np.load(path) as z:
        stored = dict(z)
    stored["clearance"] = stored["clearance"] + 0.5
    with path.open("wb") as f:
        np.savez(f, **stored)
    read = FillPool(scene, size=3, seed=5, cache_dir=tmp_path).get(1)
    assert np.allclose(read.clearance, first.clearance + 0.5)
    other_seed = FillPool(scene, size=3, seed=6, cache_dir=None).get(1)
    assert not np.allclose(first.qpos, other_seed.qpos)
    (next(tmp_path.glob("*.npz"))).write_bytes(b"torn")  # a damaged cache file is remade
    remade = FillPool(scene, size=3, seed=5, cache_dir=tmp_path).get(1)
    assert np.array_equal(first.qpos, remade.qpos)
