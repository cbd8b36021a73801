"""The final word on a grasp: close the fingers, lift 5 cm, see whether the part stays held.

The env's gripper is an open, kinematic collision model (twin/scene.py); it cannot close. This
module builds a second MuJoCo model once per scene for the physics check at the end of an
episode: the bin; per part slot a static copy (a mocap body) and a free body; a hand on a lift
joint with two geared jaws on slide joints. A check places the hand at the final TCP pose; the
target and the neighbours touching it (within 1 mm) become free bodies at their settled poses,
the rest of the pile stays as static obstacles. The jaws close with a constant force, the hand
rises 5 cm, and the part must follow within 1 cm with both jaws on it. Static obstacles are
exact for parts that rest on the target or under it; a second-order neighbour that would shift
in a real pile does not. A high impratio keeps static friction from creeping (MuJoCo's advice
for grasping); with 4 ms steps the verdicts agree with 2 ms steps on 46 of 48 test grasps.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.gripper import Gripper
from twin.parts import PartSpec
from twin.scene import PARK_DISTANCE, SceneConfig

LIFT_HEIGHT = 0.05  # m the hand rises
CONTACT_SEEN = 0.001  # m: a neighbour this close to the target counts as touching it
MAX_SLIP = 0.01  # m the part may lag behind the hand and still count as held
FINGER_MASS = 0.25  # kg per jaw


@dataclass(frozen=True)
class LiftSettings:
    """Timing and forces of the close-and-lift check."""

    timestep: float = 0.004  # s per physics step (2 ms: nearly the same verdicts, twice the cost)
    grip_force: float = 60.0  # N per jaw (small pneumatic parallel grippers: 100-300 N in all;
    # 30 N let off-centre rods turn out of the jaws, 150 N is past what 4 ms steps resolve)
    close_steps: int = 50  # at most 0.2 s to close (the jaws stop early once they grip)
    lift_steps: int = 20  # 0.08 s ramp up to LIFT_HEIGHT
    hold_steps: int = 8  # 0.03 s at the top before the part is judged
    pad_friction: float = 1.0  # rubber pads


@dataclass(frozen=True)
class LiftResult:
    held: bool
    rise: float  # m the part's origin rose
    finger_contacts: int  # how many fingers touch the part at the end (0-2)


class LiftCheck:
    """Close-and-lift physics for the parts of one scene configuration."""

    def __init__(self, config: SceneConfig, settings: LiftSettings | None = None) -> None:
        self.settings = settings or LiftSettings()
        self.specs = config.part_specs()
        self.model = _build(config, self.specs, self.settings)
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
        body = mujoco.mjtObj.mjOBJ_BODY
        n = len(self.specs)
        self._mocap = [int(m.body_mocapid[name(body, f"obstacle_{i}")]) for i in range(n)]
        self._free = np.array([name(body, f"free_{i}") for i in range(n)])
        self._free_qpos = [int(m.jnt_qposadr[m.body_jntadr[b]]) for b in self._free]
        self._body_slot = {int(b): i for i, b in enumerate(self._free)}
        self._body_slot.update({int(name(body, f"obstacle_{i}")): i for i in range(n)})
        self._lift_body = name(body, "lift")
        self._hand_body = name(body, "hand")
        self._finger_bodies = (name(body, "finger_left"), name(body, "finger_right"))
        self._jaw_dofs = [
            int(m.jnt_dofadr[name(mujoco.mjtObj.mjOBJ_JOINT, f"slide_{side}")])
            for side in ("left", "right")
        ]
        self._lift_act = name(mujoco.mjtObj.mjOBJ_ACTUATOR, "lift")
        self._finger_acts = [name(mujoco.mjtObj.mjOBJ_ACTUATOR, f) for f in ("close_l", "close_r")]

    def check(
        self,
        part_qpos: np.ndarray,
        in_bin: np.ndarray,
        target: int,
        tcp_pos: np.ndarray,
        tcp_quat: np.ndarray,
    ) -> LiftResult:
        """Squeeze and lift from the settled fill with the hand at the TCP pose (wxyz)."""
        m, d, s = self.model, self.data, self.settings
        moving = self._arrange(part_qpos, in_bin, target, {target})
        moving |= self._touching(target)
        self._arrange(part_qpos, in_bin, target, moving)
        m.body_pos[self._lift_body] = tcp_pos
        m.body_quat[self._hand_body] = tcp_quat
        held = int(self._free[target])
        mujoco.mj_forward(m, d)
        z0, h0 = float(d.xpos[held][2]), float(d.xpos[self._hand_body][2])
        d.ctrl[self._finger_acts] = s.grip_force
        vel = self._jaw_dofs
        for k in range(s.close_steps):
            mujoco.mj_step(m, d)
            if k >= 5 and abs(d.qvel[vel[0]]) < 0.002 and abs(d.qvel[vel[1]]) < 0.002:
                break  # the jaws have stopped: closed on something or on each other
        for k in range(s.lift_steps):
            d.ctrl[self._lift_act] = LIFT_HEIGHT * (k + 1) / s.lift_steps
            mujoco.mj_step(m, d)
        for _ in range(s.hold_steps):
            mujoco.mj_step(m, d)
        rise = float(d.xpos[held][2]) - z0
        hand_rise = float(d.xpos[self._hand_body][2]) - h0
        touching = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            for f in self._finger_bodies:
                if {b1, b2} == {f, held}:
                    touching.add(f)
        ok = hand_rise > 0.5 * LIFT_HEIGHT and rise >= hand_rise - MAX_SLIP and len(touching) == 2
        return LiftResult(bool(ok), rise, len(touching))

    def _arrange(self, part_qpos, in_bin, target: int, moving: set[int]) -> set[int]:
        """Reset; slots in ``moving`` become free bodies at their fill poses, the other in-bin
        slots static obstacles there; everything else waits far away, floating (gravcomp)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for i, (mocap, adr) in enumerate(zip(self._mocap, self._free_qpos, strict=True)):
            park = (PARK_DISTANCE + 0.5 * i, PARK_DISTANCE, 1.0 + 0.5 * i)
            free = i in moving
            d.mocap_pos[mocap] = part_qpos[i, :3] if in_bin[i] and not free else park
            d.mocap_quat[mocap] = part_qpos[i, 3:] if in_bin[i] and not free else (1, 0, 0, 0)
            d.qpos[adr : adr + 3] = part_qpos[i, :3] if free else (-park[0], -park[1], park[2])
            d.qpos[adr + 3 : adr + 7] = part_qpos[i, 3:] if free else (1, 0, 0, 0)
            m.body_gravcomp[self._free[i]] = 0.0 if free else 1.0
        return set(moving)

    def _touching(self, target: int) -> set[int]:
        """In-bin slots whose static copy touches the target (they move with it in the check)."""
        m, d = self.model, self.data
        held = int(self._free[target])
        geoms = np.flatnonzero(m.geom_bodyid == held)
        # contacts within the margin are reported; with gap = margin none of them is active
        m.geom_margin[geoms] = m.geom_gap[geoms] = CONTACT_SEEN
        mujoco.mj_forward(m, d)
        m.geom_margin[geoms] = m.geom_gap[geoms] = 0.0
        out = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if held in (b1, b2):
                other = b2 if b1 == held else b1
                if other in self._body_slot and other != held:
                    out.add(self._body_slot[other])
        return out


def _add_part_geoms(spec, body, part: PartSpec, prefix: str, friction, meshes: dict) -> None:
    for j, piece in enumerate(part.pieces):
        if piece.kind == "mesh":
            mesh_name = f"{part.name}_piece{j}"
            if mesh_name not in meshes:
                spec.add_mesh(name=mesh_name, uservert=np.asarray(piece.vertices).ravel())
                meshes[mesh_name] = True
            kwargs = {"type": mujoco.mjtGeom.mjGEOM_MESH, "meshname": mesh_name}
        else:
            size = list(piece.size) + [0.0] * (3 - len(piece.size))
            kind = (
                mujoco.mjtGeom.mjGEOM_CYLINDER
                if piece.kind == "cylinder"
                else mujoco.mjtGeom.mjGEOM_BOX
            )
            kwargs = {"type": kind, "size": size}
        body.add_geom(
            name=f"{prefix}_{j}",
            pos=list(piece.pos),
            quat=list(piece.quat),
            density=part.density,
            friction=friction,
            **kwargs,
        )


def _build(config: SceneConfig, specs: list[PartSpec], s: LiftSettings) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.modelname = "avstudio_lift_check"
    spec.option.timestep = s.timestep
    # MuJoCo's soft friction creeps under a steady load (a held part slowly slides out);
    # a high impratio makes static friction hold, as MuJoCo advises for grasps (elliptic
    # cones cost the same and agreed less often with a 2 ms reference)
    spec.option.impratio = 10.0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    klt, grip = config.carrier, config.gripper
    friction = [config.friction, 0.005, 0.0001]
    world = spec.worldbody
    box = mujoco.mjtGeom.mjGEOM_BOX
    world.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[2.0, 2.0, 0.1],
        pos=[0, 0, -klt.floor_thickness],
        friction=friction,
    )
    for name, half, centre in klt.boxes():
        world.add_geom(
            name=f"klt_{name}", type=box, size=list(half), pos=list(centre), friction=friction
        )
    meshes: dict[str, bool] = {}
    for i, part in enumerate(specs):
        body = world.add_body(
            name=f"obstacle_{i}", mocap=True, pos=[PARK_DISTANCE + 0.5 * i, PARK_DISTANCE, 0.1]
        )
        _add_part_geoms(spec, body, part, f"obstacle_{i}", friction, meshes)
    for i, part in enumerate(specs):
        # gravcomp 1 at compile time (MuJoCo counts such bodies then); a check sets 0 for movers
        body = world.add_body(
            name=f"free_{i}", pos=[-PARK_DISTANCE, -PARK_DISTANCE, 1.0 + 0.5 * i], gravcomp=1.0
        )
        body.add_freejoint(name=f"free_{i}_joint")
        _add_part_geoms(spec, body, part, f"free_{i}", friction, meshes)
    _add_hand(spec, world, grip, s)
    return spec.compile()


def _add_hand(spec, world, grip: Gripper, s: LiftSettings) -> None:
    """Lift joint (world z) -> hand at the TCP pose -> two fingers closing along the hand's x."""
    box, cyl = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER
    lift = world.add_body(name="lift", pos=[0, 0, 1.0], gravcomp=1.0)
    joint = lift.add_joint(name="lift_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    joint.damping = [50.0, 0.0, 0.0]
    lift.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.005, 0, 0],
        contype=0,
        conaffinity=0,
        density=1000.0,
    )
    hand = lift.add_body(name="hand", gravcomp=1.0)
    boxes = {name: (half, centre) for name, half, centre in grip.boxes()}
    half, centre = boxes["palm"]
    hand.add_geom(
        name="palm",
        type=box,
        size=list(half),
        pos=list(centre),
        density=1000.0,
        contype=3,
        conaffinity=3,
    )
    radius, half_len, z = grip.wrist()
    hand.add_geom(
        name="wrist",
        type=cyl,
        size=[radius, half_len, 0],
        pos=[0, 0, z],
        density=1000.0,
        contype=3,
        conaffinity=3,
    )
    pad = [s.pad_friction, 0.02, 0.0001]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        half, centre = boxes[f"finger_{side}"]
        finger = hand.add_body(name=f"finger_{side}", pos=list(centre), gravcomp=1.0)
        slide = finger.add_joint(
            name=f"slide_{side}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[sign, 0, 0]
        )
        slide.range = [0.0, grip.opening / 2]
        slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        slide.damping = [60.0, 0.0, 0.0]
        # a real jaw (finger + slider) weighs a few hundred grams; MuJoCo's soft contacts and
        # limits scale with the moving mass, so a 12 g finger under grip force would tunnel
        finger.add_geom(
            name=f"pad_{side}",
            type=box,
            size=list(half),
            mass=FINGER_MASS,
            friction=pad,
            condim=4,
            solref=[0.005, 1.0],
            contype=3,
            conaffinity=3,
        )
        slide.solref_limit = [0.005, 1.0]
        act = spec.add_actuator(name=f"close_{side[0]}", target=f"slide_{side}")
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_motor()
    # a parallel gripper's jaws are geared together: one blocked jaw stops the other
    couple = spec.add_equality(name="jaws_coupled", type=mujoco.mjtEq.mjEQ_JOINT)
    couple.name1, couple.name2 = "slide_left", "slide_right"
    couple.objtype = mujoco.mjtObj.mjOBJ_JOINT
    couple.solref = [0.005, 1.0]
    act = spec.add_actuator(name="lift", target="lift_z")
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.set_to_position(kp=20000.0, kv=400.0)
