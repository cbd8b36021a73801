"""The classical pipeline recovers known poses on synthetic bins from the twin's sensor."""

import numpy as np
import pytest

import twin
from twin.perception import PerceptionError
from twin.perception.estimator import ClassicalEstimator, PoseEstimator
from twin.perception.frames import observation_from_frame, scene_models
from twin.perception.metrics import add_s
from twin.perception.pipeline import Observation, PerceptionResult, perceive
from twin.sensor import VirtualSensor


def _recall(frame, obs, result, models):
    by_name = {m.name: m for m in models}
    found, total, used = 0, 0, set()
    for k, name in enumerate(frame.part_names):
        if not frame.in_bin[k] or frame.visible_fraction[k] < 0.5:
            continue
        total += 1
        model = by_name[name]
        errors = [
            (add_s(model, obs.extrinsics @ e.pose, frame.part_poses[k]), j)
            for j, e in enumerate(result.estimates)
            if e.name == name and j not in used
        ]
        if errors and min(errors)[0] < 0.1 * model.diameter:
            found += 1
            used.add(min(errors)[1])
    return found, total, len(result.estimates) - len(used)


@pytest.mark.parametrize(
    ("parts", "seed"),
    [("shifting_rod:6", 3), ("shifting_rod:2,flange_disc:2,l_bracket:1", 5)],
)
def test_recovers_known_poses(parts, seed):
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts=parts)
    env.reset(seed=seed)
    frame = VirtualSensor(env.scene).capture(env.data, seed=seed)
    obs = observation_from_frame(frame, env.scene)
    models = scene_models(env.scene)
    result = perceive(obs, models)
    found, total, false_positives = _recall(frame, obs, result, models)
    assert total >= 3
    assert found >= total - 1  # at most one miss in a small bin
    assert false_positives <= 1
    assert all(0.0 <= e.confidence <= 1.0 for e in result.estimates)
    assert set(result.timings) == {"roi", "downsample", "segment", "register", "select"}


def test_unknown_bin_finds_the_parts_itself():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:4")
    env.reset(seed=2)
    frame = VirtualSensor(env.scene).capture(env.data, seed=2)
    obs = observation_from_frame(frame, env.scene, known_bin=False)
    models = scene_models(env.scene)
    found, total, _ = _recall(frame, obs, perceive(obs, models), models)
    assert found >= total - 1


def test_a_learned_estimator_plugs_in():
    class Nothing(PoseEstimator):
        name = "nothing"

        def estimate(self, observation, models):
            return PerceptionResult([], {}, len(observation.points), 0, 0, self.name)

    obs = Observation(np.array([[0.0, 0.0, 0.7], [0.01, 0.0, 0.7]]))
    assert perceive(obs, ["shifting_rod"], Nothing()).estimates == []
    assert isinstance(ClassicalEstimator(), PoseEstimator)


def test_bad_observations_are_refused():
    with pytest.raises(PerceptionError, match="empty"):
        Observation(np.zeros((0, 3)))
    with pytest.raises(PerceptionError, match="NaN"):
        Observation(np.array([[0.0, np.nan, 0.7]]))
    with pytest.raises(PerceptionError, match="behind the camera"):
        Observation(np.array([[0.0, 0.0, -0.7]]))
    # a world-frame bin (floor at z = 0) passed as if it were in the camera frame
    floor = np.stack(np.meshgrid(np.linspace(-0.2, 0.2, 20), np.linspace(-0.15, 0.15, 20)), -1)
    world = np.column_stack([floor.reshape(-1, 2), np.full(400, 0.001)])
    with pytest.raises(PerceptionError, match="world-frame"):
        Observation(world)
    # the way out the message names: a camera 0.75 m above the floor, looking down
    camera_to_world = np.diag([1.0, -1.0, -1.0, 1.0])
    camera_to_world[2, 3] = 0.75
    seen = Observation.from_world(world, camera_to_world)
    assert np.allclose(seen.points[:, 2], 0.749) and np.allclose(seen.world_points(), world)
    with pytest.raises(PerceptionError, match="unknown model"):
        perceive(Observation(np.array([[0.0, 0.0, 0.7]])), ["sprocket"])
