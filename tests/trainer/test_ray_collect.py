"""Demo recording, fault search and clearance, and reference scoring as Ray tasks store what
the local run stores (issue 19): the same seeds give the same episodes, scenes, faults, scores.

One local Ray instance (2 CPUs) for the module; the twin is v1 with a 2-fill pool. Chunks of
2 seeds, so a recording spans several tasks and the loop stops inside one (its extra episodes
are dropped, as they must be for the store to match the local one).
"""

from __future__ import annotations

import numpy as np
import pytest

from demos_store import DemoStore
from tests.trainer.support import small_config
from trainer.collect import clear_faults, record_random_demos, search_faults
from trainer.config import dump_config
from trainer.scoring import REFERENCES, score_references
from trainer.train import build_model, build_vec_env, make_scoring_env

ray = pytest.importorskip("ray")
pytest.importorskip("twin")

# real Ray processes and twin episodes, not the unit tier
pytestmark = [pytest.mark.process, pytest.mark.slow]

ENV = "avstudio/BinPicking-v1"
KWARGS = {"fill_cache_dir": None, "pool_size": 2}


@pytest.fixture(scope="module")
def collect():
    from trainer.ray_backend import connect
    from trainer.ray_collect import RayCollect

    owns = connect(None, 2)
    remote = RayCollect(ray.get, chunk=2)
    yield remote
    remote.close()
    if owns:
        ray.shutdown()


def _episodes(store: DemoStore) -> dict[str, tuple]:
    """Each stored episode by id: its status, scene and arrays (wall times differ by nature)."""
    out = {}
    for info in store.list():
        ep = store.get(info.id)
        arrays = (ep.observations, ep.actions, ep.rewards, ep.mj_state, ep.labels)
        out[info.id] = (info.status, ep.scene_id, ep.success, ep.policy_version, arrays)
    return out


def _same_stores(a: DemoStore, b: DemoStore) -> None:
    left, right = _episodes(a), _episodes(b)
    assert sorted(left) == sorted(right)
    for key, (*meta, arrays) in left.items():
        assert meta == list(right[key][:-1]), key
        for x, y in zip(arrays, right[key][-1], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=key)
    scenes = [row["id"] for row in a.list_scenes()]
    assert scenes == [row["id"] for row in b.list_scenes()]
    for scene in scenes:  # the same snapshot: its metadata (fill seed, target, parts) and size
        assert a.get_scene(scene)[1] == b.get_scene(scene)[1]
        assert len(a.get_scene(scene)[0]) == len(b.get_scene(scene)[0])


def test_random_scene_demos_on_ray_store_what_the_local_recording_stores(collect, tmp_path):
    env = make_scoring_env(ENV, dict(KWARGS))
    with DemoStore(tmp_path / "local") as local, DemoStore(tmp_path / "ray") as remote:
        here = record_random_demos(local, env, 3)
        there = record_random_demos(remote, None, 3, episodes=collect.demos(ENV, KWARGS))
        assert here == there and here["accepted"] == 3
        _same_stores(local, remote)
        again = record_random_demos(remote, None, 3, episodes=collect.demos(ENV, KWARGS))
        assert again["recorded_now"] == 0 and remote.count() == local.count()
    env.close()


def test_the_fault_search_and_clearance_on_ray_store_the_local_faults_and_demos(collect, tmp_path):
    config = small_config("rl", 512, **{"env.id": ENV, "env.kwargs": KWARGS})
    run = tmp_path / "run"
    run.mkdir()
    from trainer.policy_model import save_policy

    venv = build_vec_env(ENV, 1, 0, "dummy", dict(KWARGS))
    model = build_model(config, venv)  # untrained: it fails most grasps
    model.save(run / "policy.zip")  # what the local backend's fault search loads
    save_policy(model, run)  # what a Ray task rebuilds it from
    dump_config(config, run / "config.yaml")
    venv.close()
    from trainer.backends import load_policy
    from trainer.evaluate import make_eval_env

    env = make_eval_env(run)
    args = {"policy_version": "rl/seed-0@x", "wanted": 2, "budget": 6, "demos_per_fault": 2}
    with DemoStore(tmp_path / "local") as local, DemoStore(tmp_path / "ray") as remote:
        here = search_faults(local, load_policy({"policy": run / "policy.zip"}), env, **args)
        there = search_faults(remote, None, None, **args, episodes=collect.faults(run))
        assert here == there and here["found"] >= 1
        _same_stores(local, remote)
        assert [f.id for f in local.faults.list()] == [f.id for f in remote.faults.list()]
        # the clearance: each fault's tries from its snapshot, every fault's first chunk at once
        recording = make_scoring_env(ENV, dict(KWARGS))
        cleared = clear_faults(local, recording, here["faults"])
        clearances = collect.clearances(ENV, KWARGS, remote, there["faults"])
        assert clear_faults(remote, None, there["faults"], episodes=clearances) == cleared
        assert cleared["demos_accepted"] >= 1
        _same_stores(local, remote)
        assert [(f.id, f.status) for f in local.faults.list()] == [
            (f.id, f.status) for f in remote.faults.list()
        ]
        recording.close()
    env.close()


def test_reference_controllers_on_ray_score_as_locally(collect):
    here = score_references(ENV, dict(KWARGS), 2)
    there = collect.references(ENV, KWARGS, 2, REFERENCES)()
    assert list(there) == list(here) == list(REFERENCES)
    assert {k: v.to_dict() for k, v in there.items()} == {k: v.to_dict() for k, v in here.items()}
    observed = collect.references(ENV, KWARGS, 2, ("demonstrator",), choose_held=False)()
    local = score_references(ENV, dict(KWARGS), 2, choose_held=False)["demonstrator"]
    assert observed["demonstrator"].to_dict() == local.to_dict()


def _without_versions(value):
    """A summary part without policy versions (a policy's name holds its zip's hash, and a
    zip's bytes carry the time it was written)."""
    if isinstance(value, dict):
        return {k: _without_versions(v) for k, v in value.items() if k != "policy_version"}
    if isinstance(value, list):
        return [_without_versions(v) for v in value]
    return value


def test_a_tiny_twin_experiment_on_ray_records_faults_and_scores_as_the_local_one(
    collect, tmp_path
):
    """RL and REF on the twin, demos, a fault and the reference controllers, once per backend
    (the Ray one joins this module's instance): the same demos, faults and scores."""
    from trainer.experiment import ExperimentOptions, run_experiment

    configs = tmp_path / "configs"
    configs.mkdir()
    twin = {"env.id": ENV, "env.kwargs": KWARGS, "checkpoint_interval": 100_000}
    for method in ("rl", "ref"):
        dump_config(small_config(method, 512, **twin), configs / f"{method}.yaml")
    options = {"methods": ("rl", "ref"), "seeds": 1, "steps": 512, "workers": 2,
               "config_dir": configs, "demos": 2, "faults": 1, "demos_per_fault": 1,
               "eval_episodes": 2, "fault_search_episodes": 6, "progress": False}  # fmt: skip
    local = run_experiment(ExperimentOptions(out=tmp_path / "local", **options))
    remote = run_experiment(ExperimentOptions(out=tmp_path / "ray", backend="ray", **options))
    for part in ("demos", "fault_search", "clearance", "references", "store"):
        assert _without_versions(remote[part]) == _without_versions(local[part]), part
    assert remote["fault_search"]["found"] == 1
    assert set(remote["references"]) == set(REFERENCES)
    stores = (DemoStore(tmp_path / name / "raw" / "data") for name in ("local", "ray"))
    with next(stores) as a, next(stores) as b:
        assert sorted(i.id for i in a.list()) == sorted(i.id for i in b.list())
