"""The BOP dataset format (Hodaň et al.), read and written: one evaluator for real and twin sets.

Layout (what is used of it)::

    DIR/models/models_info.json      {obj_id: {diameter (mm), symmetries_discrete, ...}}
    DIR/models/obj_000001.ply        mesh in millimetres
    DIR/<split>/000000/scene_camera.json   {im_id: {cam_K: 9, depth_scale: mm per unit}}
    DIR/<split>/000000/scene_gt.json       {im_id: [{obj_id, cam_R_m2c: 9, cam_t_m2c: 3 mm}]}
    DIR/<split>/000000/depth/000000.png    16-bit depth
    DIR/<split>/000000/rgb/000000.png      colour (optional)

``DIR`` may also be the split folder itself (its parent then holds ``models``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.perception.errors import PerceptionError
from twin.perception.linalg import rot_about

SPLITS = ("test", "test_primesense", "val", "train_pbr", "train")


@dataclass
class BopModel:
    obj_id: int
    path: Path  # the PLY mesh (millimetres)
    name: str  # "obj_000001", or the name the writer gave
    diameter: float  # m
    symmetries: np.ndarray  # (G, 4, 4) in metres, identity included; empty: find from mesh


@dataclass
class BopInstance:
    obj_id: int
    pose: np.ndarray  # 4×4 model → camera, metres


@dataclass
class BopImage:
    scene_id: int
    im_id: int
    depth_path: Path
    rgb_path: Path | None
    K: np.ndarray  # 3×3
    depth_scale_m: float  # metres per depth unit
    gt: list[BopInstance]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise PerceptionError(f"BOP file missing: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PerceptionError(f"{path} is not valid JSON: {exc}") from None


def _is_scene(path: Path) -> bool:
    return path.is_dir() and path.name.isdigit() and (path / "scene_camera.json").is_file()


def split_dir(root: Path, split: str | None = None) -> Path:
    """The folder whose children are the scenes."""
    if not root.is_dir():
        raise PerceptionError(f"BOP folder not found: {root}")
    if split is not None:
        if not (root / split).is_dir():
            raise PerceptionError(f"no split {split!r} in {root}")
        return root / split
    if any(_is_scene(p) for p in root.iterdir()):
        return root
    for name in SPLITS:
        if (root / name).is_dir() and any(_is_scene(p) for p in (root / name).iterdir()):
            return root / name
    raise PerceptionError(
        f"{root} holds no BOP scenes (NNNNNN/scene_camera.json) nor a split folder "
        f"({', '.join(SPLITS)})"
    )


def _symmetries(info: dict) -> np.ndarray:
    out = [np.eye(4)]
    for flat in info.get("symmetries_discrete", []):
        g = np.asarray(flat, float).reshape(4, 4)
        g[:3, 3] /= 1000.0
        out.append(g)
    for cont in info.get("symmetries_continuous", []):
        axis = np.asarray(cont["axis"], float)
        offset = np.asarray(cont.get("offset", [0, 0, 0]), float) / 1000.0
        base = list(out)
        for k in range(1, 36):
            rot = rot_about(axis, 2 * np.pi * k / 36)
            turn = np.eye(4)
            turn[:3, :3], turn[:3, 3] = rot, offset - rot @ offset
            out += [turn @ g for g in base]
    return np.array(out) if len(out) > 1 else np.zeros((0, 4, 4))


def read_models(root: Path, models_dir: Path | None = None) -> dict[int, BopModel]:
    """The dataset's models (``models_dir`` or ``models`` beside/above the split)."""
    candidates = [models_dir] if models_dir else [root / "models", root.parent / "models"]
    found = next((c for c in candidates if c is not None and c.is_dir()), None)
    if found is None:
        raise PerceptionError(f"no models folder for {root} (looked for models/ here and above)")
    info = _read_json(found / "models_info.json")
    out = {}
    for key, item in info.items():
        obj_id = int(key)
        path = found / f"obj_{obj_id:06d}.ply"
        if not path.is_file():
            raise PerceptionError(f"model mesh missing: {path}")
        out[obj_id] = BopModel(
            obj_id,
            path,
            str(item.get("name", f"obj_{obj_id:06d}")),
            float(item["diameter"]) / 1000.0,
            _symmetries(item),
        )
    return out


def iter_images(split: Path) -> Iterator[BopImage]:
    """Every image of every scene, in order."""
    for scene in sorted(p for p in split.iterdir() if _is_scene(p)):
        cams = _read_json(scene / "scene_camera.json")
        gts = _read_json(scene / "scene_gt.json") if (scene / "scene_gt.json").is_file() else {}
        for key in sorted(cams, key=int):
            cam = cams[key]
            im = int(key)
            depth = scene / "depth" / f"{im:06d}.png"
            rgb = next(
                (
                    p
                    for ext in (".png", ".jpg")
                    if (p := scene / "rgb" / f"{im:06d}{ext}").is_file()
                ),
                None,
            )
            gt = []
            for g in gts.get(key, []):
                pose = np.eye(4)
                pose[:3, :3] = np.asarray(g["cam_R_m2c"], float).reshape(3, 3)
                pose[:3, 3] = np.asarray(g["cam_t_m2c"], float) / 1000.0
                gt.append(BopInstance(int(g["obj_id"]), pose))
            yield BopImage(
                int(scene.name),
                im,
                depth,
                rgb,
                np.asarray(cam["cam_K"], float).reshape(3, 3),
                float(cam.get("depth_scale", 1.0)) / 1000.0,
                gt,
            )


# -- writing ------------------------------------------------------------------------------


def write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))


def model_info(diameter: float, points: np.ndarray, symmetry) -> dict:
    """models_info.json entry (millimetres) from a model's samples and symmetry group."""
    lo, hi = points.min(axis=0) * 1000, points.max(axis=0) * 1000
    out = {
        "diameter": round(diameter * 1000, 4),
        "min_x": lo[0],
        "min_y": lo[1],
        "min_z": lo[2],
        "size_x": hi[0] - lo[0],
        "size_y": hi[1] - lo[1],
        "size_z": hi[2] - lo[2],
    }
    out = {k: round(float(v), 4) for k, v in out.items()}
    discrete = []
    for rot in symmetry.discrete[1:]:
        g = np.eye(4)
        g[:3, :3], g[:3, 3] = rot, (symmetry.centre - rot @ symmetry.centre) * 1000
        discrete.append(np.round(g, 6).ravel().tolist())
    if discrete:
        out["symmetries_discrete"] = discrete
    if symmetry.axis is not None:
        out["symmetries_continuous"] = [
            {
                "axis": np.round(symmetry.axis, 6).tolist(),
                "offset": np.round(symmetry.centre * 1000, 4).tolist(),
            }
        ]
    return out


def gt_entry(obj_id: int, pose: np.ndarray) -> dict:
    return {
        "obj_id": int(obj_id),
        "cam_R_m2c": np.round(pose[:3, :3], 8).ravel().tolist(),
        "cam_t_m2c": np.round(pose[:3, 3] * 1000, 4).tolist(),
    }


def camera_entry(K: np.ndarray, depth_scale_m: float) -> dict:
    return {
        "cam_K": np.round(np.asarray(K, float), 6).ravel().tolist(),
        "depth_scale": depth_scale_m * 1000,
    }
