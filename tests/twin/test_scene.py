import mujoco
import numpy as np
import pytest

from twin.rotations import mat_to_quat
from twin.scene import FLOOR, GRIPPER, PART, WALL, Scene, SceneConfig, parse_parts

DOWN = mat_to_quat(np.diag([1.0, -1.0, -1.0]))


def touches(scene: Scene, pos) -> set[int]:
    d = mujoco.MjData(scene.model)
    scene.place_gripper(d, np.asarray(pos, float), DOWN)
    mujoco.mj_kinematics(scene.model, d)
    mujoco.mj_collision(scene.model, d)
    cats = set()
    for c in d.contact[: d.ncon]:
        cats |= {int(scene.geom_category[c.geom1]), int(scene.geom_category[c.geom2])}
    return cats - {GRIPPER}


def test_scene_holds_bin_parts_and_gripper():
    scene = Scene(SceneConfig(parts=parse_parts("shifting_rod:3,flange_disc:1,l_bracket:1")))
    m = scene.model
    assert scene.n_parts == 5
    assert m.nmocap == 1 and scene.mocap == 0
    assert {int(c) for c in scene.geom_category} == {GRIPPER, FLOOR, WALL, PART}
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in scene.gripper_geoms}
    assert {"gripper_finger_left", "gripper_finger_right", "gripper_palm"} <= names
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp_site") >= 0


def test_gripper_contacts_floor_and_walls_but_not_air():
    scene = Scene(SceneConfig(parts=("shifting_rod",)))
    hx, _ = scene.config.carrier.half_inner
    assert touches(scene, [0.0, 0.0, 0.08]) == set()
    assert touches(scene, [0.0, 0.0, -0.003]) == {FLOOR}
    assert touches(scene, [hx - 0.01, 0.0, 0.06]) == {WALL}


def test_episode_mode_ignores_part_contacts_that_fill_mode_resolves():
    scene = Scene(SceneConfig(parts=("shifting_rod", "shifting_rod")))
    d = mujoco.MjData(scene.model)
    for i, adr in enumerate(scene.part_qpos):  # two rods crossing through each other
        d.qpos[adr : adr + 7] = [0.0, 0.0, 0.013 + 0.005 * i, 1, 0, 0, 0]
    scene.place_gripper(d, np.array([0, 0, 0.3]), DOWN)
    mujoco.mj_kinematics(scene.model, d)
    mujoco.mj_collision(scene.model, d)
    assert d.ncon == 0
    scene.set_mode("fill")
    mujoco.mj_collision(scene.model, d)
    assert d.ncon > 0
    scene.set_mode("episode")
    with pytest.raises(ValueError, match="mode"):
        scene.set_mode("physics")


def test_part_slot_parsing():
    assert parse_parts({"shifting_rod": 2, "l_bracket": 1}) == (
        "shifting_rod",
        "shifting_rod",
        "l_bracket",
    )
    assert parse_parts("flange_disc:2") == ("flange_disc", "flange_disc")
    with pytest.raises(ValueError, match="name:count"):
        parse_parts("shifting_rod:many")
    with pytest.raises(ValueError, match="at least one"):
        parse_parts({})
