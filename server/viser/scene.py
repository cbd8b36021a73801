"""Scene drawing: one small function a thing, shared by the live tab, the replay and the ghost.

Each takes a viser scene (``client.scene``: per tab) and the plain geometry of
`server.core.geometry` (lists in the world frame: metres, wxyz quaternions) and returns the
handles it made, so the caller can move or remove them.

Colours: the target part orange, other parts grey, the bin blue, the grasp area green, the
gripper violet (never the target's orange); on success the grasp band and the target turn
bright green (`show_success`). The AV cloud: flat, by height or by instance (`cloud_colours`);
viser 1.1.1's point clouds have no opacity, so a cloud below full opacity is drawn as small
translucent octahedra, one per point (`draw_cloud_splats`, at most `MAX_SPLATS`).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import viser

TARGET_COLOUR, PART_COLOUR, BIN_COLOUR = (240, 140, 40), (185, 188, 196), (41, 82, 158)
GRIPPER_COLOUR, AREA_COLOUR, CLOUD_COLOUR = (150, 90, 230), (60, 210, 90), (90, 200, 140)
SUCCESS_COLOUR, BACKGROUND_COLOUR = (40, 240, 110), (150, 150, 150)
AREA_OPACITY = 0.45
Colour = tuple[int, int, int]
CloudColouring = Literal["flat", "height", "instance"]
MAX_SPLATS = 20_000  # translucent cloud points: more are thinned evenly
# distinct hues for instances (cycled); none is the target's orange or the gripper's violet
INSTANCE_PALETTE = np.array(
    [
        (31, 119, 180), (44, 160, 44), (214, 39, 40), (23, 190, 207), (188, 189, 34),
        (227, 119, 194), (140, 86, 75), (255, 187, 120), (152, 223, 138), (174, 199, 232),
    ],
    dtype=np.uint8,
)  # fmt: skip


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
        opacity=AREA_OPACITY,
    )


def show_success(area: Any, target: Any | None, success: bool) -> None:
    """Light the grasp band and the target part up (success) or back to their colours."""
    area.color = SUCCESS_COLOUR if success else AREA_COLOUR
    area.opacity = 1.0 if success else AREA_OPACITY
    if target is not None:
        target.color = SUCCESS_COLOUR if success else TARGET_COLOUR


def cloud_colours(
    points: np.ndarray, mode: CloudColouring, parts: list[dict[str, Any]] | None = None
) -> np.ndarray:
    """Per-point colours (N×3 uint8): flat, by height (blue low → yellow high), or by instance
    (the nearest part within its reach, `cloud_instances`; the rest grey)."""
    n = len(points)
    if mode == "height":
        z = points[:, 2]
        span = float(z.max() - z.min()) if n else 0.0
        t = (z - z.min()) / span if span > 0 else np.zeros(n)
        low, high = np.array([40, 70, 200]), np.array([250, 220, 40])
        return (low + t[:, None] * (high - low)).astype(np.uint8)
    if mode == "instance":
        labels = cloud_instances(points, parts or [])
        colours = np.tile(np.array(BACKGROUND_COLOUR, np.uint8), (n, 1))
        hit = labels >= 0
        colours[hit] = INSTANCE_PALETTE[labels[hit] % len(INSTANCE_PALETTE)]
        return colours
    return np.tile(np.array(CLOUD_COLOUR, np.uint8), (n, 1))


def cloud_instances(points: np.ndarray, parts: list[dict[str, Any]]) -> np.ndarray:
    """Which part each point belongs to (index into ``parts``; -1: bin or background): the
    nearest part origin, when the point is within that part's mesh radius (+3 mm)."""
    if not len(parts) or not len(points):
        return np.full(len(points), -1)
    centres = np.array([p["position"] for p in parts], dtype=np.float32)
    radii = np.array(
        [
            float(np.linalg.norm(np.asarray(p["mesh"]["vertices"]).reshape(-1, 3), axis=1).max())
            for p in parts
        ]
    )
    dist = np.linalg.norm(points[:, None, :3] - centres[None], axis=2)  # N × parts
    nearest = dist.argmin(axis=1)
    inside = dist[np.arange(len(points)), nearest] <= radii[nearest] + 0.003
    return np.where(inside, nearest, -1)


def draw_cloud(
    scene: viser.SceneApi,
    points: np.ndarray,
    name: str,
    colours: np.ndarray | Colour = CLOUD_COLOUR,
    point_size: float = 0.002,
) -> Any:
    """An AV scene's point cloud (N×3 float32, sent as float32)."""
    return scene.add_point_cloud(
        name, points, colors=colours, point_size=point_size, precision="float32"
    )


OCTAHEDRON_VERTICES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float32
)
OCTAHEDRON_FACES = np.array(
    [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
    dtype=np.uint32,
)


def draw_cloud_splats(
    scene: viser.SceneApi,
    points: np.ndarray,
    name: str,
    colours: np.ndarray,
    point_size: float,
    opacity: float,
) -> Any:
    """A translucent cloud: one octahedron of ``point_size`` across per point (thinned evenly
    to `MAX_SPLATS`), all at ``opacity``."""
    keep = np.linspace(0, len(points) - 1, min(len(points), MAX_SPLATS)).astype(int)
    n = len(keep)
    return scene.add_batched_meshes_simple(
        name,
        OCTAHEDRON_VERTICES * (point_size / 2),
        OCTAHEDRON_FACES,
        batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1)),
        batched_positions=np.ascontiguousarray(points[keep, :3], dtype=np.float32),
        batched_colors=np.ascontiguousarray(colours[keep], dtype=np.uint8),
        opacity=opacity,
        lod="off",
        flat_shading=True,
        cast_shadow=False,
        receive_shadow=False,
    )


def draw_estimates(
    scene: viser.SceneApi, estimates: list[dict[str, Any]], root: str
) -> list[tuple[Any, Any, float]]:
    """Each pose estimate as a frame with its class and confidence as a label; returns
    (frame, label, confidence) per estimate."""
    out = []
    for i, est in enumerate(estimates):
        frame = scene.add_frame(
            f"{root}/estimates/{i}",
            axes_length=0.04,
            axes_radius=0.002,
            position=tuple(est["position"]),
            wxyz=tuple(est["wxyz"]),
        )
        label = scene.add_label(
            f"{root}/estimates/{i}/label",
            f"{est['class']} {est['confidence']:.2f}",
            position=(0.0, 0.0, 0.03),
        )
        out.append((frame, label, float(est["confidence"])))
    return out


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
