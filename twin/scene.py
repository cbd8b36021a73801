"""MuJoCo scene of the cell: the KLT on the ground, N free parts and the mocap-driven gripper.

Collision filtering has two modes on one model, switched by :meth:`Scene.set_mode`:

- ``fill``: parts collide with each other, the bin and the ground (physics settles a fill);
  the gripper collides with nothing.
- ``episode``: only gripper-vs-world pairs are tested (parts stay where the fill left them,
  so part-vs-part contacts would only cost time). ``mj_kinematics`` + ``mj_collision`` then
  answer "does the gripper touch anything?" in microseconds.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from twin.gripper import Gripper
from twin.klt import KLT_4147, Klt
from twin.parts import PartError, PartSpec, resolve_part

GRIPPER, FLOOR, WALL, PART = 0, 1, 2, 3
CATEGORY_NAMES = {FLOOR: "floor", WALL: "wall", PART: "part"}
PARK_DISTANCE = 5.0  # m from the bin: where parts that fell out of the bin are kept


@dataclass(frozen=True)
class SceneConfig:
    """What the scene holds: the carrier, the part slots (one part type per slot), the gripper."""

    parts: tuple[str | PartSpec, ...] = ("shifting_rod",) * 10
    carrier: Klt = KLT_4147
    gripper: Gripper = field(default_factory=Gripper)
    friction: float = 0.6

    def part_specs(self) -> list[PartSpec]:
        return [resolve_part(p) for p in self.parts]

    def key(self) -> str:
        """A stable text key of everything that shapes the physics (for fill caches)."""
        names = ",".join(p if isinstance(p, str) else _spec_digest(p) for p in self.parts)
        return f"{names}|{self.carrier}|{self.gripper}|{self.friction}|mujoco{mujoco.__version__}"


def parse_parts(parts) -> tuple[str | PartSpec, ...]:
    """Part slots from a tuple of names/specs, a {name: count} dict or "rod:8,flange_disc:2"."""
    if isinstance(parts, str):
        items = {}
        for chunk in filter(None, (c.strip() for c in parts.split(","))):
            name, _, count = chunk.partition(":")
            try:
                items[name.strip()] = int(count) if count else 1
            except ValueError:
                raise PartError(f"bad part count in {chunk!r}; write name:count") from None
        parts = items
    if isinstance(parts, dict):
        if any(not isinstance(n, int) or n < 0 for n in parts.values()):
            raise PartError(f"part counts must be integers >= 0, got {parts}")
        slots = tuple(name for name, n in parts.items() for _ in range(n))
    else:
        slots = tuple(parts)
    if not slots:
        raise PartError("a scene needs at least one part")
    for slot in slots:
        resolve_part(slot)  # raises PartError with the list of known parts
    return slots


class Scene:
    """The compiled model plus the indices the env and the fill need."""

    def __init__(self, config: SceneConfig | None = None) -> None:
        self.config = config or SceneConfig()
        if not self.config.parts:
            raise ValueError("a scene needs at least one part slot")
        self.specs = self.config.part_specs()
        self.model = _build_model(self.config, self.specs)
        m = self.model
        self.n_parts = len(self.specs)
        self.part_body = np.array(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"part_{i}")
                for i in range(self.n_parts)
            ]
        )
        self.part_qpos = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self.part_body])
        self.part_dof = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self.part_body])
        self.tcp_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tcp")
        self.mocap = int(m.body_mocapid[self.tcp_body])
        self.gripper_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "gripper")
        self.gripper_qpos = int(m.jnt_qposadr[m.body_jntadr[self.gripper_body]])
        self.geom_category = np.full(m.ngeom, PART, dtype=np.int8)
        self.geom_part = np.full(m.ngeom, -1, dtype=np.int32)
        body_to_part = {int(b): i for i, b in enumerate(self.part_body)}
        for g in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if m.geom_bodyid[g] == self.gripper_body:
                self.geom_category[g] = GRIPPER
            elif name in ("ground", "klt_floor"):
                self.geom_category[g] = FLOOR
            elif name.startswith("klt_wall"):
                self.geom_category[g] = WALL
            self.geom_part[g] = body_to_part.get(int(m.geom_bodyid[g]), -1)
        self.gripper_geoms = np.flatnonzero(self.geom_category == GRIPPER)
        self._mode = ""
        self.set_mode("episode")

    def set_mode(self, mode: str) -> None:
        """Switch collision filtering between ``fill`` and ``episode`` (see module docstring)."""
        if mode == self._mode:
            return
        if mode not in ("fill", "episode"):
            raise ValueError(f"scene mode must be 'fill' or 'episode', not {mode!r}")
        grip = self.geom_category == GRIPPER
        m = self.model
        if mode == "fill":
            m.geom_contype[grip], m.geom_conaffinity[grip] = 0, 0
            m.geom_contype[~grip], m.geom_conaffinity[~grip] = 2, 3
        else:
            m.geom_contype[grip], m.geom_conaffinity[grip] = 1, 0
            m.geom_contype[~grip], m.geom_conaffinity[~grip] = 2, 1
        self._mode = mode

    def place_gripper(self, data: mujoco.MjData, pos: np.ndarray, quat: np.ndarray) -> None:
        """Put the commanded TCP (mocap) and the gripper body at one pose, kinematically."""
        data.mocap_pos[self.mocap] = pos
        data.mocap_quat[self.mocap] = quat
        a = self.gripper_qpos
        data.qpos[a : a + 3] = pos
        data.qpos[a + 3 : a + 7] = quat

    def park_position(self, slot: int) -> np.ndarray:
        """Where a part that left the bin is kept, far from everything and from each other."""
        return np.array([PARK_DISTANCE + 0.5 * slot, PARK_DISTANCE, 0.1])


def _spec_digest(part: PartSpec) -> str:
    digest = hashlib.sha1(part.name.encode())
    for piece in part.pieces:
        digest.update(repr((piece.kind, piece.size, piece.pos, piece.quat)).encode())
        if piece.vertices is not None:
            digest.update(np.ascontiguousarray(piece.vertices, dtype=float).tobytes())
    return f"{part.name}#{digest.hexdigest()[:16]}"


def _build_model(config: SceneConfig, specs: Sequence[PartSpec]) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.modelname = "avstudio_bin_picking"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    klt, grip = config.carrier, config.gripper
    friction = [config.friction, 0.005, 0.0001]  # sliding, torsional, rolling
    world = spec.worldbody
    box, cyl = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER
    world.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[2.0, 2.0, 0.1],
        pos=[0, 0, -klt.floor_thickness],
        rgba=[0.35, 0.36, 0.38, 1],
        friction=friction,
    )
    for name, half, centre in klt.boxes():
        world.add_geom(
            name=f"klt_{name}",
            type=box,
            size=list(half),
            pos=list(centre),
            rgba=[0.16, 0.32, 0.62, 1],
            friction=friction,
        )
    meshes: dict[str, list[str]] = {}
    for i, part in enumerate(specs):
        body = world.add_body(name=f"part_{i}", pos=[PARK_DISTANCE + 0.5 * i, PARK_DISTANCE, 0.1])
        # a little damping ends the endless rolling of round parts, so fills come to rest
        body.add_freejoint(name=f"part_{i}_joint").damping = [0.002, 0.0, 0.0]
        if part.name not in meshes:
            meshes[part.name] = []
            for j, piece in enumerate(part.pieces):
                if piece.kind == "mesh":
                    mesh_name = f"{part.name}_piece{j}"
                    spec.add_mesh(name=mesh_name, uservert=np.asarray(piece.vertices).ravel())
                    meshes[part.name].append(mesh_name)
                else:
                    meshes[part.name].append("")
        for j, piece in enumerate(part.pieces):
            kwargs = {}
            if piece.kind == "mesh":
                kwargs = {"type": mujoco.mjtGeom.mjGEOM_MESH, "meshname": meshes[part.name][j]}
            else:
                size = list(piece.size) + [0.0] * (3 - len(piece.size))
                kwargs = {"type": cyl if piece.kind == "cylinder" else box, "size": size}
            body.add_geom(
                name=f"part_{i}_{j}",
                pos=list(piece.pos),
                quat=list(piece.quat),
                density=part.density,
                rgba=list(part.rgba),
                friction=friction,
                **kwargs,
            )
    # MuJoCo never collides two static bodies, and a mocap body counts as static: the mocap body
    # is the commanded TCP, and a free gripper body welded to it carries the collision model.
    # Episodes place the gripper kinematically at the mocap pose; full physics uses the weld.
    world.add_body(name="tcp", mocap=True, pos=[0, 0, 1.0], quat=[0, 1, 0, 0])
    body = world.add_body(name="gripper", pos=[0, 0, 1.0], quat=[0, 1, 0, 0], gravcomp=1.0)
    body.add_freejoint(name="gripper_joint")
    body.add_site(name="tcp_site", size=[0.004, 0, 0], rgba=[1, 0.2, 0.2, 1])
    for name, half, centre in grip.boxes():
        body.add_geom(
            name=f"gripper_{name}",
            type=box,
            size=list(half),
            pos=list(centre),
            rgba=[0.85, 0.45, 0.1, 1],
            density=1000.0,
        )
    radius, half_len, z = grip.wrist()
    body.add_geom(
        name="gripper_wrist",
        type=cyl,
        size=[radius, half_len, 0],
        pos=[0, 0, z],
        rgba=[0.7, 0.7, 0.72, 1],
        density=1000.0,
    )
    weld = spec.add_equality(name="gripper_to_tcp", type=mujoco.mjtEq.mjEQ_WELD)
    weld.name1, weld.name2 = "gripper", "tcp"
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    return spec.compile()
