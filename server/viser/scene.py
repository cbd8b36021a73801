"""Scene drawing: one small function a thing, shared by the live tab, the replay and the ghost.

Each takes a viser scene (``client.scene``: per tab) and the plain geometry of
`server.core.geometry` (lists in the world frame: metres, wxyz quaternions) and returns the
handles it made, so the caller can move or remove them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

TARGET_COLOUR, PART_COLOUR, BIN_COLOUR = (240, 140, 40), (185, 188, 196), (41, 82, 158)
GRIPPER_COLOUR, AREA_COLOUR, CLOUD_COLOUR = (220, 110, 30), (60, 210, 90), (90, 200, 140)
Colour = tuple[int, int, int]


def draw_bin(
    scene: viser.SceneApi,
    boxes: list[dict[str, Any]],
    name: str,
    wall_opacity: float | None = None,
) -> list[Any]:
    """The bin's slabs (``name`` formats with the slab's index ``i``); the floor is slab 0,
    always opaque, the walls get ``wall_opacity``."""
    return [
        scene.add_box(
            name.format(i=i),
            color=BIN_COLOUR,
            dimensions=tuple(box["size"]),
            position=tuple(box["position"]),
            opacity=wall_opacity if i else None,
        )
        for i, box in enumerate(boxes)
    ]


def draw_parts(scene: viser.SceneApi, parts: list[dict[str, Any]], root: str) -> list[Any]:
    """Every part as a mesh under ``{root}/parts/{slot}``; the target part in orange."""
    handles = []
    for part in parts:
        mesh = part["mesh"]
        handles.append(
            scene.add_mesh_simple(
                f"{root}/parts/{part['slot']}",
                np.asarray(mesh["vertices"], dtype=np.float32).reshape(-1, 3),
                np.asarray(mesh["faces"], dtype=np.uint32).reshape(-1, 3),
                color=TARGET_COLOUR if part["target"] else PART_COLOUR,
                position=tuple(part["position"]),
                wxyz=tuple(part["wxyz"]),
            )
        )
    return handles


def draw_grasp_area(scene: viser.SceneApi, area: dict[str, Any], name: str) -> Any:
    """The target's grasp area as a thin translucent green bar."""
    return scene.add_box(
        name,
        color=AREA_COLOUR,
        dimensions=(0.012, 2 * area["half_length"] + 0.012, 0.012),
        position=tuple(area["position"]),
        wxyz=tuple(area["wxyz"]),
        opacity=0.45,
    )


def draw_cloud(scene: viser.SceneApi, points: np.ndarray, name: str) -> Any:
    """An AV scene's point cloud (N×3 float32, sent as float32)."""
    return scene.add_point_cloud(
        name, points, colors=CLOUD_COLOUR, point_size=0.002, precision="float32"
    )


def draw_estimates(scene: viser.SceneApi, estimates: list[dict[str, Any]], root: str) -> None:
    """Each pose estimate as a frame with its class and confidence as a label."""
    for i, est in enumerate(estimates):
        scene.add_frame(
            f"{root}/estimates/{i}",
            axes_length=0.04,
            axes_radius=0.002,
            position=tuple(est["position"]),
            wxyz=tuple(est["wxyz"]),
        )
        scene.add_label(
            f"{root}/estimates/{i}/label",
            f"{est['class']} {est['confidence']:.2f}",
            position=(0.0, 0.0, 0.03),
        )


def draw_tcp(
    scene: viser.SceneApi,
    name: str,
    position: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    wxyz: tuple[float, float, float, float] | np.ndarray = (1.0, 0.0, 0.0, 0.0),
) -> Any:
    """The TCP's frame (small axes); a gripper goes under it with `draw_gripper`."""
    return scene.add_frame(name, axes_length=0.03, axes_radius=0.0015, position=position, wxyz=wxyz)


def draw_gripper(
    scene: viser.SceneApi, mesh, name: str, color: Colour, opacity: float | None = None
) -> Any:
    """The gripper's collision mesh (a trimesh: `server.core.geometry.gripper_mesh`)."""
    return scene.add_mesh_simple(
        name,
        np.asarray(mesh.vertices, dtype=np.float32),
        np.asarray(mesh.faces, dtype=np.uint32),
        color=color,
        opacity=opacity,
    )
