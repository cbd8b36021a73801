"""Gripper-versus-world contact tests and what a contact is reported as.

Why a module of its own: v1 (a contact at the step's end pose) and v2 (contacts along the
motion, with a margin) test contact differently but must name a contact the same way, the
name ``info["collision"]`` reports: ``"target"``, ``"part"``, ``"wall"`` or ``"floor"``, the
most telling first when the gripper touches several things.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco

from twin.scene import CATEGORY_NAMES, GRIPPER, PART, Scene

CONTACT_RANK = {"target": 0, "part": 1, "wall": 2, "floor": 3}


def place_gripper(scene: Scene, data: mujoco.MjData, p, q) -> int:
    """Put the gripper at TCP position ``p``, quaternion ``q`` and find its contacts.

    Returns ``data.ncon``; the contacts are in ``data.contact``.
    """
    adr = scene.gripper_qpos
    data.qpos[adr : adr + 3] = p
    data.qpos[adr + 3 : adr + 7] = q
    mujoco.mj_kinematics(scene.model, data)
    mujoco.mj_collision(scene.model, data)
    return data.ncon


def contact_kind(scene: Scene, target: int, g1: int, g2: int) -> str:
    """What the gripper touches in a contact: 'target', 'part', 'wall' or 'floor'."""
    cat = scene.geom_category
    other = g2 if cat[g1] == GRIPPER else g1
    if cat[other] == PART:
        return "target" if scene.geom_part[other] == target else "part"
    return CATEGORY_NAMES[int(cat[other])]


def most_telling(scene: Scene, target: int, contact, indices: Iterable[int]) -> str | None:
    """The most telling of the contacts ``indices`` of ``data.contact``: the target, another
    part, a wall, the floor; ``None`` when there are none."""
    best = None
    for i in indices:
        name = contact_kind(scene, target, int(contact.geom1[i]), int(contact.geom2[i]))
        if best is None or CONTACT_RANK[name] < CONTACT_RANK[best]:
            best = name
    return best
