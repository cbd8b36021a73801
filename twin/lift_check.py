"""The final word on a grasp: close the fingers, lift 5 cm, see whether the part stays held.

The env's gripper is an open, kinematic collision model (twin/scene.py); it cannot close. This
module builds second MuJoCo models for the physics check at the end of an episode: the bin; per
part slot a static copy (a mocap body); free bodies for the parts that move; a hand on a lift
joint with two geared jaws on slide joints. A check places the hand at the final TCP pose; the
target and the neighbours touching it (within 1 mm) become free bodies at their settled poses,
the rest of the pile stays as static obstacles. The jaws close with a constant force, the hand
rises 5 cm, and the part must follow within 1 cm with both jaws on it. Static obstacles are
exact for parts that rest on the target or under it; a second-order neighbour that would shift
in a real pile does not. A high impratio keeps static friction from creeping (MuJoCo's advice
for grasping); with 4 ms steps the verdicts agree with 2 ms steps on 46 of 48 test grasps.

Why several models: the reference model (``reduced=False``) holds a free body for every slot and
parks the ones that do not move far away; those idle bodies still cost every physics step
(60 of its 63 degrees of freedom). The default path compiles, once per scene and per kind of
moving set (the part types of the target and its touching neighbours, in slot order), a model
with free bodies for those parts only, and keeps the rest identical: the same bodies in the same
order, the same sparse Jacobians and the same solver tolerance scale (``meaninertia x nv``), so
a check computes the same physics on fewer idle numbers. ``tests/twin/test_lift_check.py``
compares both paths' verdicts on demonstrator and random grasps.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.gripper import Gripper
from twin.parts import PartSpec
from twin.scene import PARK_DISTANCE, SceneConfig, _spec_digest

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


class _Physics:
    """One compiled check model, its data and the ids a check uses.

    ``free`` is one body per free part (the reference model: one per slot, by slot; a reduced
    model: one per moving slot, in slot order); ``slot_of`` maps obstacle and free bodies to
    the slot they stand for (free bodies of a reduced model: set at each check).
    """

    def __init__(self, model: mujoco.MjModel, n_slots: int) -> None:
        self.model, self.data = model, mujoco.MjData(model)
        m = model
        name = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
        body, joint, act = (
            mujoco.mjtObj.mjOBJ_BODY,
            mujoco.mjtObj.mjOBJ_JOINT,
            mujoco.mjtObj.mjOBJ_ACTUATOR,
        )
        self.obstacles = np.array([name(body, f"obstacle_{i}") for i in range(n_slots)])
        mocap = m.body_mocapid[self.obstacles]
        assert (mocap == np.arange(n_slots)).all()  # obstacles are the mocap bodies, by slot
        n_free = sum(1 for b in range(m.nbody) if m.body(b).name.startswith("free_"))
        self.free = np.array([name(body, f"free_{j}") for j in range(n_free)], dtype=int)
        self.free_qpos = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self.free], dtype=int)
        # the free joints come first, 7 numbers each: the parts' qpos is one block
        assert (self.free_qpos == 7 * np.arange(n_free)).all()
        self.lift_body, self.hand_body = name(body, "lift"), name(body, "hand")
        self.finger_bodies = (name(body, "finger_left"), name(body, "finger_right"))
        self.jaw_dofs = [
            int(m.jnt_dofadr[name(joint, f"slide_{side}")]) for side in ("left", "right")
        ]
        self.lift_act = name(act, "lift")
        self.finger_acts = [name(act, f) for f in ("close_l", "close_r")]
        self.slot_of = np.full(m.nbody, -1)
        self.slot_of[self.obstacles] = np.arange(n_slots)


class LiftCheck:
    """Close-and-lift physics for the parts of one scene configuration.

    ``reduced`` (default): per check, a model with free bodies for the moving parts only
    (compiled once per kind of moving set, then reused); ``False``: the reference model with a
    free body for every slot (the slow path the reduced one is tested against).
    """

    def __init__(
        self, config: SceneConfig, settings: LiftSettings | None = None, *, reduced: bool = True
    ) -> None:
        self.settings = settings or LiftSettings()
        self.specs = config.part_specs()
        self.reduced = reduced
        self._config = config
        n = len(self.specs)
        self._full = _Physics(_build(config, self.specs, self.settings, range(n)), n)
        self._full.slot_of[self._full.free] = np.arange(n)
        self._digest = [_spec_digest(s) for s in self.specs]
        # the solver's tolerance scale 1 / (meaninertia * max(1, nv)) of the reference model:
        # a reduced model keeps it, so that its solver stops after the same iterations
        self._inertia_scale = self._full.model.stat.meaninertia * max(1, self._full.model.nv)
        self._jacobian = _effective_jacobian(self._full.model)
        self._full.model.opt.jacobian = self._jacobian
        self._reduced: dict[tuple[str, ...], _Physics] = {}
        self._park = np.array(
            [(PARK_DISTANCE + 0.5 * i, PARK_DISTANCE, 1.0 + 0.5 * i) for i in range(n)]
        )
        self._free_park = self._park * (-1.0, -1.0, 1.0)

    @property
    def model(self) -> mujoco.MjModel:
        """The reference model (a free body per slot)."""
        return self._full.model

    def check(
        self,
        part_qpos: np.ndarray,
        in_bin: np.ndarray,
        target: int,
        tcp_pos: np.ndarray,
        tcp_quat: np.ndarray,
    ) -> LiftResult:
        """Squeeze and lift from the settled fill with the hand at the TCP pose (wxyz)."""
        part_qpos, in_bin = np.asarray(part_qpos, float), np.asarray(in_bin, bool)
        probe = self._physics((target,)) if self.reduced else self._full
        self._arrange(probe, part_qpos, in_bin, [target])
        moving = sorted({target} | self._touching(probe, target))
        phys = self._physics(tuple(moving)) if self.reduced else self._full
        self._arrange(phys, part_qpos, in_bin, moving)
        return self._squeeze(phys, target, tcp_pos, tcp_quat)

    # -- internals -------------------------------------------------------------------------
    def _physics(self, moving: tuple[int, ...]) -> _Physics:
        """The reduced model for these moving slots (built on first use, by part types)."""
        key = tuple(self._digest[i] for i in moving)
        phys = self._reduced.get(key)
        if phys is None:
            specs = [self.specs[i] for i in moving]
            model = _build(self._config, self.specs, self.settings, range(len(moving)), specs)
            model.opt.jacobian = self._jacobian
            model.stat.meaninertia = self._inertia_scale / max(1, model.nv)
            phys = self._reduced[key] = _Physics(model, len(self.specs))
        return phys

    def _arrange(self, phys: _Physics, part_qpos, in_bin, moving: list[int]) -> None:
        """Reset; slots in ``moving`` become free bodies at their fill poses, the other in-bin
        slots static obstacles there; everything else waits far away, floating (gravcomp)."""
        m, d = phys.model, phys.data
        mujoco.mj_resetData(m, d)
        n = len(self.specs)
        is_moving = np.zeros(n, bool)
        is_moving[moving] = True
        static = (in_bin & ~is_moving)[:, None]
        d.mocap_pos[:n] = np.where(static, part_qpos[:, :3], self._park)
        d.mocap_quat[:n] = np.where(static, part_qpos[:, 3:], _IDENTITY)
        k = len(phys.free)
        block = d.qpos[: 7 * k].reshape(k, 7)
        if phys is self._full:  # a free body per slot: the movers at their poses, others parked
            mov = is_moving[:, None]
            block[:, :3] = np.where(mov, part_qpos[:, :3], self._free_park)
            block[:, 3:] = np.where(mov, part_qpos[:, 3:], _IDENTITY)
            m.body_gravcomp[phys.free] = np.where(is_moving, 0.0, 1.0)
        else:  # a free body per mover, in slot order
            block[:] = part_qpos[moving]
            m.body_gravcomp[phys.free] = 0.0
            phys.slot_of[phys.free] = moving

    def _touching(self, phys: _Physics, target: int) -> set[int]:
        """In-bin slots whose static copy touches the target (they move with it in the check)."""
        m, d = phys.model, phys.data
        held = int(phys.free[phys.slot_of[phys.free].tolist().index(target)])
        geoms = np.flatnonzero(m.geom_bodyid == held)
        # contacts within the margin are reported; with gap = margin none of them is active
        m.geom_margin[geoms] = m.geom_gap[geoms] = CONTACT_SEEN
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        m.geom_margin[geoms] = m.geom_gap[geoms] = 0.0
        n = d.ncon
        if n == 0:
            return set()
        b1 = m.geom_bodyid[d.contact.geom1[:n]]
        b2 = m.geom_bodyid[d.contact.geom2[:n]]
        other = np.concatenate([b2[b1 == held], b1[b2 == held]])
        slots = phys.slot_of[other]
        return {int(s) for s in slots[(slots >= 0) & (slots != target)]}

    def _squeeze(self, phys: _Physics, target: int, tcp_pos, tcp_quat) -> LiftResult:
        """Close the jaws, lift, hold, judge; the parts are arranged already."""
        m, d, s = phys.model, phys.data, self.settings
        m.body_pos[phys.lift_body] = tcp_pos
        m.body_quat[phys.hand_body] = tcp_quat
        held = int(phys.free[phys.slot_of[phys.free].tolist().index(target)])
        hand = phys.hand_body
        mujoco.mj_forward(m, d)
        z0, h0 = float(d.xpos[held][2]), float(d.xpos[hand][2])
        d.ctrl[phys.finger_acts] = s.grip_force
        v0, v1 = phys.jaw_dofs
        qvel, step = d.qvel, mujoco.mj_step
        for k in range(s.close_steps):
            step(m, d)
            if k >= 5 and abs(qvel[v0]) < 0.002 and abs(qvel[v1]) < 0.002:
                break  # the jaws have stopped: closed on something or on each other
        ctrl, lift_act = d.ctrl, phys.lift_act
        for k in range(s.lift_steps):
            ctrl[lift_act] = LIFT_HEIGHT * (k + 1) / s.lift_steps
            step(m, d)
        for _ in range(s.hold_steps):
            step(m, d)
        rise = float(d.xpos[held][2]) - z0
        hand_rise = float(d.xpos[hand][2]) - h0
        n = d.ncon
        b1 = m.geom_bodyid[d.contact.geom1[:n]]
        b2 = m.geom_bodyid[d.contact.geom2[:n]]
        touching = {
            f
            for f in phys.finger_bodies
            if ((b1 == f) & (b2 == held) | (b1 == held) & (b2 == f)).any()
        }
        ok = hand_rise > 0.5 * LIFT_HEIGHT and rise >= hand_rise - MAX_SLIP and len(touching) == 2
        return LiftResult(bool(ok), rise, len(touching))


_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _effective_jacobian(model: mujoco.MjModel) -> int:
    """The Jacobian layout MuJoCo picks for ``model`` (auto: sparse from 60 dofs on)."""
    if model.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO:
        return int(
            mujoco.mjtJacobian.mjJAC_SPARSE if model.nv >= 60 else mujoco.mjtJacobian.mjJAC_DENSE
        )
    return int(model.opt.jacobian)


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


def _build(
    config: SceneConfig,
    specs: list[PartSpec],
    s: LiftSettings,
    free: range,
    free_specs: list[PartSpec] | None = None,
) -> mujoco.MjModel:
    """The check model: obstacles for every slot in ``specs``, free bodies ``free_{j}`` for
    ``j in free`` shaped as ``free_specs[j]`` (default: ``specs[j]``), the hand."""
    free_specs = specs if free_specs is None else free_specs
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
    for i in free:
        part = free_specs[i]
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
