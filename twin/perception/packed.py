"""Packed boxes in a foreign tote: the twin scene the real structured-light scans resemble.

Box-shaped products of a few sizes (several of one height, one with a nearly square
cross-section) packed tightly in rows on the floor of a plastic tote that is not a KLT (thin
walls, another size), with 1-4 mm gaps and a few degrees of yaw: not dropped, placed. Some
scenes leave gaps (a box taken out) and stack a few boxes on a second layer.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.klt import Klt
from twin.parts import GraspArea, PartSpec, Piece
from twin.scene import Scene, SceneConfig

# a 400 × 300 plastic tote with thin walls and a thin floor (not a VDA KLT)
FOREIGN_TOTE = Klt(
    name="plastic tote 400x300",
    inner_length=0.370,
    inner_width=0.270,
    inner_height=0.110,
    outer_length=0.390,
    outer_width=0.290,
    floor_thickness=0.004,
)
CARDBOARD_DENSITY = 300.0  # kg/m³ of a packed product


def box_part(name: str, size_mm: tuple[float, float, float], rgba) -> PartSpec:
    """A closed box product, its frame at the centre, x along its longest side."""
    half = tuple(s / 2000 for s in size_mm)
    grasp = GraspArea(
        center=(0.0, 0.0, half[2]),
        rotation=((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
        half_length=max(half[0] - 0.015, 0.001),
        position_tolerance=0.01,
    )
    return PartSpec(name, (Piece("box", half),), grasp, density=CARDBOARD_DENSITY, rgba=rgba)


BOXES = (
    box_part("box_long", (110.0, 42.0, 40.0), (0.80, 0.55, 0.30, 1.0)),  # nearly square section
    box_part("box_short", (55.0, 42.0, 40.0), (0.30, 0.50, 0.80, 1.0)),  # same height: coplanar
    box_part("box_flat", (80.0, 60.0, 25.0), (0.85, 0.85, 0.80, 1.0)),
)
SLOTS_PER_TYPE = 14


@dataclass
class PackedScene:
    scene: Scene
    data: mujoco.MjData

    @classmethod
    def build(cls, tote: Klt = FOREIGN_TOTE) -> PackedScene:
        parts = tuple(b for b in BOXES for _ in range(SLOTS_PER_TYPE))
        scene = Scene(SceneConfig(parts=parts, carrier=tote))
        return cls(scene, mujoco.MjData(scene.model))

    def pack(self, seed: int, rolled: float = 0.0) -> int:
        """Place boxes in rows across the tote (seeded); the number placed.

        ``rolled``: the share of near-square boxes laid on their other long side (turned 90°
        about the long axis: a 110 × 40 top, 42 mm high), so that a set can check that the
        face-up decision is not biased towards the usual one (0 leaves the draws unchanged).
        """
        rng = np.random.default_rng(seed)
        scene, data = self.scene, self.data
        mujoco.mj_resetData(scene.model, data)
        scene.place_gripper(data, np.array([0.0, 0.0, 1.5]), np.array([1.0, 0.0, 0.0, 0.0]))
        for slot in range(scene.n_parts):
            a = scene.part_qpos[slot]
            data.qpos[a : a + 3] = scene.park_position(slot)
            data.qpos[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0)
        hx, hy = scene.config.carrier.half_inner
        free = {k: list(range(k * SLOTS_PER_TYPE, (k + 1) * SLOTS_PER_TYPE)) for k in range(3)}
        placed: list[tuple[int, float, float, float, float]] = []  # slot, x, y, z, yaw
        on_side: set[int] = set()  # slots laid on their other long side
        y = -hy + 0.002
        while True:
            kind = int(rng.choice(3, p=(0.45, 0.35, 0.2)))
            spec = BOXES[kind]
            lx, ly, lz = (2 * s for s in spec.pieces[0].size)
            across = rng.random() < 0.25 and kind != 2  # a row of boxes turned across
            row_depth = lx if across else ly
            if y + row_depth > hy - 0.001:
                break
            x = -hx + 0.002
            while free[kind]:
                length = ly if across else lx
                if x + length > hx - 0.001:
                    break
                gap = rng.uniform(0.001, 0.004)
                yaw = (np.pi / 2 if across else 0.0) + rng.choice([0.0, np.pi])
                yaw += np.deg2rad(rng.uniform(-2.0, 2.0))
                if rng.random() > 0.08:  # now and then a box is missing from the row
                    roll = rolled > 0 and kind != 2 and rng.random() < rolled
                    slot = free[kind].pop()
                    if roll:
                        on_side.add(slot)
                    z = (ly if roll else lz) / 2
                    placed.append((slot, x + length / 2, y + row_depth / 2, z, yaw))
                x += length + gap
            y += row_depth + rng.uniform(0.001, 0.004)
        # a few boxes on a second layer, each on its own first-layer box of at least its size
        first = list(placed)
        for _ in range(int(rng.integers(0, 4))):
            if not first:
                break
            below = first.pop(int(rng.integers(len(first))))
            kind = _kind(below[0])
            if kind == 0 and rng.random() < 0.5:
                kind = 1  # a short box on a long one
            if not free[kind]:
                continue
            lz = 2 * BOXES[kind].pieces[0].size[2]
            z = 2 * below[3] + lz / 2 + 0.0005
            yaw = below[4] + np.deg2rad(rng.uniform(-4.0, 4.0))
            placed.append((free[kind].pop(), below[1], below[2], z, yaw))
        for slot, px, py, pz, yaw in placed:
            a = scene.part_qpos[slot]
            data.qpos[a : a + 3] = (px, py, pz)
            quat = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
            if slot in on_side:  # then 90° about the box's own long (x) axis
                quat = _quat_mul(quat, np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]))
            data.qpos[a + 3 : a + 7] = quat
        mujoco.mj_forward(scene.model, data)
        return len(placed)


def _kind(slot: int) -> int:
    return slot // SLOTS_PER_TYPE


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions: rotation ``a`` after ``b`` (body)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )
