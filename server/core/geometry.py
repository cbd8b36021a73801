"""What a client draws: the bin, the parts, the grasp area, the gripper and AV extras.

Everything here is read from a live env (and, in AV mode, the scene snapshot's point cloud and
pose estimates) and returned as plain lists in the world frame (= the twin's bin frame: metres,
z up, quaternions wxyz). It is the ``SceneGeometry`` of docs/api.md, shared by the REST route,
the viser scene and the WebXR client.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import trimesh

from twin.rotations import mat_to_quat, quat_to_mat

IDENTITY = [1.0, 0.0, 0.0, 0.0]
CLOUD_ARRAY_NAMES = ("points", "cloud", "point_cloud")


def _mesh_dict(mesh: trimesh.Trimesh) -> dict[str, list]:
    return {
        "vertices": np.asarray(mesh.vertices, dtype=float).round(6).ravel().tolist(),
        "faces": np.asarray(mesh.faces, dtype=int).ravel().tolist(),
    }


@functools.lru_cache(maxsize=64)
def _part_mesh(spec) -> trimesh.Trimesh:
    return spec.mesh()


@functools.lru_cache(maxsize=8)
def gripper_mesh(gripper) -> trimesh.Trimesh:
    """The gripper's collision model (fingers, palm, wrist) as one mesh in the TCP frame."""
    pieces = []
    for _, half, centre in gripper.boxes():
        box = trimesh.creation.box(extents=2 * np.asarray(half))
        box.apply_translation(centre)
        pieces.append(box)
    radius, half_len, z = gripper.wrist()
    wrist = trimesh.creation.cylinder(radius=radius, height=2 * half_len, sections=24)
    wrist.apply_translation((0.0, 0.0, z))
    pieces.append(wrist)
    mesh = trimesh.util.concatenate(pieces)
    assert isinstance(mesh, trimesh.Trimesh)  # meshes in, one mesh out
    return mesh


def part_mesh(spec) -> trimesh.Trimesh:
    """A part's visual mesh in its own frame (cached per part type)."""
    return _part_mesh(spec)


def bin_boxes(env) -> list[dict[str, list[float]]]:
    """The carrier's floor and wall slabs as boxes (full extents)."""
    carrier = env.config.scene.carrier
    return [
        {"size": [2 * h for h in half], "position": list(centre), "wxyz": list(IDENTITY)}
        for _, half, centre in carrier.boxes()
    ]


def tcp_pose(env) -> dict[str, list[float]]:
    position, rotation = env.tcp_pose()
    return {"position": position.tolist(), "wxyz": mat_to_quat(rotation).tolist()}


def parts(env) -> list[dict[str, Any]]:
    """Every part in the bin with its pose (parts parked outside the bin are left out)."""
    fill, scene = env.fill, env.scene
    out = []
    for slot, spec in enumerate(scene.specs):
        if not fill.in_bin[slot]:
            continue
        qpos = fill.qpos[slot]
        out.append(
            {
                "slot": slot,
                "class": spec.name,
                "target": slot == env.target,
                "position": qpos[:3].tolist(),
                "wxyz": qpos[3:].tolist(),
            }
        )
    return out


def grasp_area(env) -> dict[str, Any]:
    """The target's grasp area in the world: its frame and the half length it may slide."""
    pos, rot = env.target_pose()
    area = env.scene.specs[env.target].grasp
    g_pos = pos + rot @ np.asarray(area.center)
    g_rot = rot @ area.matrix
    return {
        "position": g_pos.tolist(),
        "wxyz": mat_to_quat(g_rot).tolist(),
        "half_length": float(area.half_length),
    }


def cloud_points(snapshot) -> np.ndarray | None:
    """The snapshot's point cloud (N, 3) float32 in the world frame, if it carries one."""
    if snapshot is None:
        return None
    for name in CLOUD_ARRAY_NAMES:
        arr = snapshot.arrays.get(name)
        if arr is not None and arr.ndim == 2 and arr.shape[1] >= 3 and len(arr):
            return np.ascontiguousarray(arr[:, :3], dtype="<f4")
    return None


def estimates(snapshot) -> list[dict[str, Any]]:
    """Pose estimates a perception snapshot carries (``meta["estimates"]``), normalised."""
    if snapshot is None:
        return []
    raw = (
        snapshot.meta.get("estimates")
        or (snapshot.meta.get("perception") or {}).get("estimates")
        or []
    )
    out = []
    for item in raw if isinstance(raw, list) else []:
        if not isinstance(item, dict):
            continue
        try:
            if "pose" in item:  # the perception pipeline: a 4x4 world pose
                pose = np.asarray(item["pose"], dtype=float).reshape(4, 4)
                item = {**item, "position": pose[:3, 3].tolist(), "rotation": pose[:3, :3]}
            position = [float(v) for v in item["position"]][:3]
            if "wxyz" in item:
                wxyz = [float(v) for v in item["wxyz"]][:4]
            elif "rotation" in item:
                wxyz = mat_to_quat(np.asarray(item["rotation"], dtype=float)).tolist()
            else:
                wxyz = list(IDENTITY)
        except (KeyError, TypeError, ValueError):
            continue
        out.append(
            {
                "class": str(item.get("class", item.get("class_name", "part"))),
                "confidence": float(item.get("confidence", item.get("score")) or 0.0),
                "position": position,
                "wxyz": wxyz,
            }
        )
    return out


def scene_geometry(env, snapshot=None, cloud_url: str | None = None) -> dict[str, Any]:
    """The ``SceneGeometry`` of docs/api.md for the env's current episode."""
    meshes = {}
    part_list = parts(env)
    for item in part_list:
        spec = env.scene.specs[item["slot"]]
        if spec.name not in meshes:
            meshes[spec.name] = _mesh_dict(part_mesh(spec))
        item["mesh"] = meshes[spec.name]
    has_cloud = cloud_points(snapshot) is not None
    return {
        "bin": {"boxes": bin_boxes(env)},
        "parts": part_list,
        "grasp_area": grasp_area(env),
        "gripper": {"mesh": _mesh_dict(gripper_mesh(env.config.scene.gripper))},
        "tcp": tcp_pose(env),
        "cloud_url": cloud_url if has_cloud else None,
        "estimates": estimates(snapshot),
    }


def quat_matrix(wxyz) -> np.ndarray:
    return quat_to_mat(np.asarray(wxyz, dtype=float))
