"""A physics twin built from pose estimates: the parts where the camera saw them, made valid.

Estimated poses are never exact, so two parts can overlap a little or float above the floor.
:func:`twin_from_estimates` puts each detected part at its estimated pose in a fresh
:class:`~twin.env.BinPickingEnv` (one part slot per estimate, in the bin frame = the twin's
world), lets physics settle them briefly (``settle_time``, part-vs-part collisions on) so that
interpenetration resolves, and reports how far each part moved from its estimate. The env is
left at the start of an episode on the settled fill, ready for :meth:`Snapshot.from_env`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.fill import Fill
from twin.klt import KLT_4147, KLT_6429, Klt
from twin.parts import PartSpec
from twin.perception.errors import PerceptionError
from twin.perception.models import PartModel
from twin.rotations import mat_to_quat, quat_to_mat, rot_about
from twin.scene import PART, SceneConfig

CARRIERS = {k.name: k for k in (KLT_4147, KLT_6429)}


@dataclass
class RebuildReport:
    """How the settled twin differs from the estimates (per slot, in estimate order)."""

    displacement: np.ndarray  # (n,) m the part's origin moved while settling (mean/max: in bin)
    rotation: np.ndarray  # (n,) rad it turned
    penetration_before: float  # m, deepest part-part / part-bin overlap at the estimates
    penetration_after: float  # m, after settling
    in_bin: np.ndarray  # (n,) bool

    def to_dict(self) -> dict:
        return {
            "displacement_m": np.round(self.displacement, 5).tolist(),
            "rotation_rad": np.round(self.rotation, 5).tolist(),
            "mean_displacement_m": round(float(self.displacement[self.in_bin].mean()), 5)
            if self.in_bin.any()
            else 0.0,
            "max_displacement_m": round(float(self.displacement[self.in_bin].max()), 5)
            if self.in_bin.any()
            else 0.0,
            "n_left_bin": int((~self.in_bin).sum()),
            "penetration_before_m": round(self.penetration_before, 5),
            "penetration_after_m": round(self.penetration_after, 5),
            "in_bin": self.in_bin.tolist(),
        }


def twin_from_estimates(
    parts: list[tuple[PartModel, np.ndarray]],
    *,
    carrier: Klt = KLT_4147,
    settle_time: float = 0.3,
    damping: float = 0.9,
    env_options: dict | None = None,
):
    """(env, report) with ``parts`` = [(model, pose model → bin frame 4×4), ...] settled."""
    from twin.env import BinPickingEnv
    from twin.grasping import plan_fill_grasps

    if not parts:
        raise PerceptionError(
            "no parts were detected, so there is no twin to build: check the models and "
            "the cloud (is it of the bin, in metres, in the camera frame?)"
        )
    specs: list[PartSpec] = [model.physics_spec() for model, _ in parts]
    slots = tuple(spec.name if _is_builtin(spec) else spec for spec in specs)
    options = {"fill_cache_dir": None, "pool_size": 1, **(env_options or {})}
    env = BinPickingEnv(scene=SceneConfig(parts=slots, carrier=carrier), **options)
    scene, m = env.scene, env.model
    qpos = np.zeros((len(parts), 7))
    for i, (model, pose) in enumerate(parts):
        spec_pose = pose @ np.linalg.inv(model.spec_offset)  # spec frame → bin frame
        qpos[i, :3] = spec_pose[:3, 3]
        qpos[i, 3:] = mat_to_quat(spec_pose[:3, :3])
    d = mujoco.MjData(m)
    scene.set_mode("fill")
    try:
        scene.place_gripper(d, np.array([0.0, 0.0, 3.0]), np.array([0.0, 1.0, 0.0, 0.0]))
        for i, adr in enumerate(scene.part_qpos):
            d.qpos[adr : adr + 7] = qpos[i]
        mujoco.mj_forward(m, d)
        before = _max_penetration(scene, d)
        # damped steps: overlaps resolve and parts sink onto their supports without being
        # flung about by the penalty forces of the initial interpenetration
        dofs = np.concatenate([np.arange(a, a + 6) for a in scene.part_dof])
        for _ in range(int(settle_time / m.opt.timestep)):
            mujoco.mj_step(m, d)
            d.qvel[dofs] *= damping
        mujoco.mj_forward(m, d)
        after = _max_penetration(scene, d)
        settled = np.array([d.qpos[a : a + 7] for a in scene.part_qpos])
    finally:
        scene.set_mode("episode")
    settled[:, 3:] /= np.linalg.norm(settled[:, 3:], axis=1, keepdims=True)
    hx, hy = carrier.half_inner
    in_bin = (
        (np.abs(settled[:, 0]) < hx)
        & (np.abs(settled[:, 1]) < hy)
        & (settled[:, 2] > -0.005)
        & (settled[:, 2] < carrier.inner_height + 0.1)
    )
    for slot in np.flatnonzero(~in_bin):
        settled[slot] = np.concatenate([scene.park_position(int(slot)), [1.0, 0.0, 0.0, 0.0]])
    moved = np.linalg.norm(settled[:, :3] - qpos[:, :3], axis=1)
    turned = np.array(
        [
            _angle(quat_to_mat(a[3:]).T @ quat_to_mat(b[3:]))
            for a, b in zip(qpos, settled, strict=True)
        ]
    )
    clearance, grasp = plan_fill_grasps(scene, settled, in_bin)
    fill = Fill(settled, in_bin, clearance, grasp, 0, settle_time)
    target = int(np.argmax(clearance)) if in_bin.any() else 0
    start_rot = rot_about(np.array([0.0, 0.0, 1.0]), 0.0) @ np.diag([1.0, -1.0, -1.0])
    env._start_episode(
        fill, target, np.zeros(3), np.eye(3), np.array([0.0, 0.0, 0.22]), mat_to_quat(start_rot), 0
    )
    return env, RebuildReport(moved, turned, before, after, in_bin)


def _is_builtin(spec: PartSpec) -> bool:
    from twin.parts import BUILTIN_PARTS

    return spec.name in BUILTIN_PARTS and spec.visual is None


def _angle(rot: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)))


def _max_penetration(scene, d: mujoco.MjData) -> float:
    """Deepest overlap (m, >= 0) among contacts that involve a part."""
    worst = 0.0
    cat = scene.geom_category
    for k in range(d.ncon):
        c = d.contact[k]
        if cat[c.geom1] == PART or cat[c.geom2] == PART:
            worst = max(worst, -float(c.dist))
    return worst


def env_from_snapshot(snapshot, part_specs: dict[str, PartSpec] | None = None):
    """A BinPickingEnv whose scene holds the snapshot's part slots (restore it with
    ``snapshot.restore(env)``); ``part_specs`` supplies user parts by name."""
    from twin.env import BinPickingEnv
    from twin.parts import BUILTIN_PARTS

    scene = snapshot.config["scene"]
    slots = []
    for name in scene["parts"]:
        if part_specs and name in part_specs:
            slots.append(part_specs[name])
        elif name in BUILTIN_PARTS:
            slots.append(name)
        else:
            raise PerceptionError(
                f"snapshot part {name!r} is a user model: pass its PartSpec in part_specs "
                "(the snapshot's meta['perception']['models'] names the file)"
            )
    carrier = CARRIERS.get(scene.get("carrier"), KLT_4147)
    return BinPickingEnv(
        scene=SceneConfig(parts=tuple(slots), carrier=carrier, friction=scene.get("friction", 0.6)),
        fill_cache_dir=None,
        pool_size=1,
    )
