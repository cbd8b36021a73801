"""Loaders for real input: point clouds (PLY/PCD/XYZ), 16-bit depth PNGs and pinhole intrinsics.

Every loader takes a path or in-memory bytes (uploads: pass ``filename`` for the format) and
raises :class:`PerceptionError` with what is wrong and what to do. Clouds come back as float64
(N, 3) arrays in metres, in the frame they were recorded in (a sensor's: the camera frame).
"""

from __future__ import annotations

import io
import math
import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.perception.cloud_files import MAX_POINTS, parse_cloud
from twin.perception.errors import PerceptionError
from twin.perception.sanity import check_depth_scale

CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
MAX_SCENE_EXTENT = 20.0  # m: a bin scan wider than this is almost surely in mm
MAX_DEPTH_PIXELS = 4096 * 4096  # pixels of one depth PNG (documented in docs/server.md)
DEFLATE_MAX_RATIO = 1100  # zlib cannot expand data more than ~1032 : 1
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def unit_scale(units: str) -> float:
    """Metres per unit of ``units`` (m, cm, mm, in)."""
    try:
        return UNITS[units]
    except (KeyError, TypeError):
        raise PerceptionError(f"unknown unit {units!r}; use one of {sorted(UNITS)}") from None


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (OpenCV: x right, y down, z forward)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def parse(cls, value: str | Sequence[float] | Intrinsics) -> Intrinsics:
        """From ``"fx,fy,cx,cy"``, a 4-sequence or a 3×3 matrix."""
        if isinstance(value, Intrinsics):
            return value
        if isinstance(value, str):
            parts = [p for p in value.replace(" ", ",").split(",") if p]
            try:
                nums = [float(p) for p in parts]
            except ValueError:
                raise PerceptionError(
                    f"intrinsics {value!r} are not numbers; write fx,fy,cx,cy in pixels"
                ) from None
        else:
            arr = np.asarray(value, dtype=float)
            if arr.shape == (3, 3):
                nums = [arr[0, 0], arr[1, 1], arr[0, 2], arr[1, 2]]
            else:
                nums = arr.ravel().tolist()
        if len(nums) != 4:
            raise PerceptionError(
                f"intrinsics need 4 numbers fx,fy,cx,cy (pixels), got {len(nums)}: {value!r}"
            )
        fx, fy, cx, cy = nums
        if not all(math.isfinite(v) for v in nums) or fx <= 0 or fy <= 0:
            raise PerceptionError(f"intrinsics fx, fy must be finite and > 0, got {nums}")
        return cls(fx, fy, cx, cy)

    def check_image(self, width: int, height: int) -> None:
        """Refuse intrinsics that cannot belong to a ``width`` × ``height`` image."""
        if not (0 <= self.cx <= width and 0 <= self.cy <= height):
            raise PerceptionError(
                f"principal point ({self.cx}, {self.cy}) lies outside the {width}×{height} "
                "depth image: check the order fx,fy,cx,cy and that they are for this resolution"
            )
        if not (0.1 * width <= self.fx <= 50 * width and 0.1 * height <= self.fy <= 50 * height):
            raise PerceptionError(
                f"focal lengths fx={self.fx}, fy={self.fy} px are implausible for a "
                f"{width}×{height} image (field of view over 160° or under 1°): "
                "intrinsics must be in pixels for this resolution"
            )
        if not 0.67 <= self.fx / self.fy <= 1.5:
            raise PerceptionError(
                f"fx={self.fx} and fy={self.fy} px differ by more than 1.5×: a depth camera's "
                "pixels are square; check the order fx,fy,cx,cy"
            )
        if abs(self.cx - width / 2) > 0.3 * width or abs(self.cy - height / 2) > 0.3 * height:
            raise PerceptionError(
                f"principal point ({self.cx}, {self.cy}) is far from the centre of the "
                f"{width}×{height} depth image: are the intrinsics for another resolution "
                "(or cx, cy swapped)?"
            )

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy)


def _source(source, filename: str | None, what: str) -> tuple[Path | None, bytes | None, str]:
    """(path or None, bytes or None, lower-case suffix) of a path-or-bytes input."""
    if isinstance(source, bytes | bytearray | memoryview):
        if not filename:
            raise PerceptionError(f"{what} bytes need a filename to tell the format (e.g. x.ply)")
        data = bytes(source)
        if not data:
            raise PerceptionError(f"{what} upload {filename!r} is empty")
        return None, data, Path(filename).suffix.lower()
    if not isinstance(source, str | os.PathLike):
        raise PerceptionError(f"{what} must be a file path or bytes, not {type(source).__name__}")
    path = Path(source)
    if not path.is_file():
        raise PerceptionError(f"{what} file not found: {path}")
    return path, None, path.suffix.lower()


def load_cloud(
    source: str | os.PathLike | bytes,
    *,
    filename: str | None = None,
    units: str = "m",
    drop_invalid: bool = False,
) -> np.ndarray:
    """An (N, 3) float64 point cloud in metres from a PLY/PCD/XYZ file or its bytes.

    NaN/inf points are refused unless ``drop_invalid`` (organized sensor clouds mark missing
    pixels with NaN: drop them on purpose). A cloud wider than 20 m is refused as probably
    being in millimetres (pass ``units="mm"``). Files are parsed by
    :mod:`twin.perception.cloud_files` (never by open3d's reader, which can abort the process),
    at most ``MAX_POINTS`` points.
    """
    scale = unit_scale(units)
    path, data, suffix = _source(source, filename, "point cloud")
    name = str(path) if path else filename
    if suffix not in CLOUD_SUFFIXES:
        raise PerceptionError(
            f"unsupported point cloud format {suffix or '(none)'!r} ({name}); "
            f"use one of {', '.join(CLOUD_SUFFIXES)}"
        )
    points = parse_cloud(data if data is not None else path.read_bytes(), suffix, name)
    if points.size == 0:
        raise PerceptionError(
            f"{name} holds no points: it is empty or not a readable {suffix[1:].upper()} cloud"
        )
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        bad = int((~finite).sum())
        if not drop_invalid:
            raise PerceptionError(
                f"{name} has {bad} of {len(points)} points with NaN/inf coordinates; "
                "drop them with drop_invalid=True (CLI: --drop-invalid) if they mark missing pixels"
            )
        points = points[finite]
        if len(points) == 0:
            raise PerceptionError(f"{name}: every point is NaN/inf, nothing to perceive")
    if scale != 1.0:
        points *= scale
    extent = float(np.ptp(points, axis=0).max())
    if extent > MAX_SCENE_EXTENT:
        raise PerceptionError(
            f"{name} is {extent:.1f} m across with units {units!r}: a bin scan is under 20 m; "
            "is the cloud in millimetres (units='mm', CLI --units mm)?"
        )
    return points


def load_depth(
    source: str | os.PathLike | bytes,
    *,
    depth_scale: float,
    intrinsics: str | Sequence[float] | Intrinsics,
    filename: str | None = None,
) -> tuple[np.ndarray, Intrinsics]:
    """A 16-bit depth PNG as an (H, W) float32 image in metres (0 = no return) and its intrinsics.

    ``depth_scale`` is metres per PNG unit (0.001 for millimetre PNGs, as RealSense writes).
    The PNG's header is checked before decoding (:func:`png_header`): at most
    ``MAX_DEPTH_PIXELS`` pixels and ``MAX_POINTS`` valid ones.
    """
    from PIL import Image

    path, data, suffix = _source(source, filename, "depth image")
    name = str(path) if path else filename
    if suffix != ".png":
        raise PerceptionError(f"depth image {name} must be a 16-bit PNG, not {suffix or 'none'!r}")
    try:
        scale = float(depth_scale)
    except (TypeError, ValueError):
        raise PerceptionError(f"depth scale must be a number, got {depth_scale!r}") from None
    if not math.isfinite(scale) or scale <= 0:
        raise PerceptionError(f"depth scale must be > 0 metres per unit, got {depth_scale!r}")
    if scale >= 1.0:
        raise PerceptionError(
            f"depth scale {scale:g} is metres per PNG unit (0.001 for millimetre PNGs); "
            f"did you mean {1.0 / scale:g}?"
        )
    intr = Intrinsics.parse(intrinsics)
    if data is None:
        data = path.read_bytes()
    width, height = png_header(data, name)
    Image.MAX_IMAGE_PIXELS = MAX_DEPTH_PIXELS  # PIL's own bomb check, as a second line
    try:
        with Image.open(io.BytesIO(data)) as img:
            img.load()
            mode, image = img.mode, np.array(img)
    except Exception as exc:  # PIL raises OSError, SyntaxError, ValueError, zlib errors...
        why = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise PerceptionError(f"{name} is not a readable PNG: {why}") from None
    if mode not in ("I;16", "I;16B", "I;16L", "I") or image.ndim != 2:
        raise PerceptionError(
            f"{name} is a {mode} image; a depth image must be a single-channel 16-bit PNG "
            "(an 8-bit or colour PNG has lost the depth)"
        )
    if image.shape != (height, width):
        raise PerceptionError(f"{name} decodes to {image.shape}, not its header's {width}×{height}")
    valid = int(np.count_nonzero(image > 0))
    if valid == 0:
        raise PerceptionError(f"{name} has no valid depth (every pixel is 0)")
    if valid > MAX_POINTS:
        raise PerceptionError(
            f"{name} has {valid:,} valid depth pixels; the studio takes at most {MAX_POINTS:,} "
            "points per scan (crop or bin the image)"
        )
    intr.check_image(width, height)
    check_depth_scale(image, scale)
    depth = image.astype(np.float32)
    depth *= np.float32(scale)
    return depth, intr


def png_header(data: bytes, name: str) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR, checked before anything is decoded.

    Refuses images over ``MAX_DEPTH_PIXELS`` and headers that claim more pixels than the
    file's compressed bytes can hold (a 74-byte file cannot be a 14000 × 14000 image).
    """
    if len(data) < 33 or not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise PerceptionError(f"{name} is not a readable PNG (no PNG signature and IHDR)")
    width, height, bits = struct.unpack(">IIB", data[16:25])
    if width == 0 or height == 0:
        raise PerceptionError(f"{name} is a PNG of {width}×{height} pixels: no image")
    if width * height > MAX_DEPTH_PIXELS:
        raise PerceptionError(
            f"{name} is {width}×{height} pixels; the studio takes depth images of at most "
            f"{MAX_DEPTH_PIXELS:,} pixels (4096×4096)"
        )
    if width * height * max(bits, 8) // 8 > DEFLATE_MAX_RATIO * len(data):
        raise PerceptionError(
            f"{name} claims {width}×{height} pixels but is only {len(data):,} bytes: "
            "its header is wrong (no PNG compresses that far)"
        )
    return width, height


def depth_to_cloud(depth: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame (N, 3) points of the valid pixels and their flat pixel indices."""
    flat = np.flatnonzero(depth.ravel() > 0)
    z = depth.ravel()[flat].astype(np.float64)
    v, u = np.divmod(flat, depth.shape[1])
    pts = np.column_stack(
        [(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z]
    )
    return pts, flat


def save_depth_png(depth: np.ndarray, depth_scale: float = 0.0001) -> bytes:
    """A float depth image (m) as 16-bit PNG bytes with ``depth_scale`` metres per unit."""
    from PIL import Image

    units = np.clip(np.round(np.asarray(depth, float) / depth_scale), 0, 65535).astype(np.uint16)
    buf = io.BytesIO()
    Image.fromarray(units).save(buf, format="PNG")
    return buf.getvalue()


def save_cloud_ply(points: np.ndarray) -> bytes:
    """An (N, 3) cloud as binary little-endian PLY bytes (the format open3d and PCL read)."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n"
    )
    return header.encode() + pts.tobytes()


def load_color(source: str | os.PathLike | bytes, shape: tuple[int, ...]) -> np.ndarray:
    """An 8-bit RGB PNG/JPEG (a file, or an upload's bytes) aligned with a depth image of
    ``shape`` (H, W), as (H, W, 3)."""
    from PIL import Image

    if isinstance(source, bytes):
        path: Any = "the colour image"
        opened: Any = io.BytesIO(source)
    else:
        path = opened = Path(source)
        if not path.is_file():
            raise PerceptionError(f"colour image file not found: {path}")
    Image.MAX_IMAGE_PIXELS = MAX_DEPTH_PIXELS
    try:
        with Image.open(opened) as img:
            rgb = np.asarray(img.convert("RGB"))
    except Exception as exc:  # PIL raises many types for malformed files
        raise PerceptionError(f"{path} is not a readable image: {exc}") from None
    if rgb.shape[:2] != tuple(shape[:2]):
        raise PerceptionError(
            f"colour image {path} is {rgb.shape[1]}×{rgb.shape[0]}, the depth image "
            f"{shape[1]}×{shape[0]}: it must be aligned with (registered to) the depth image"
        )
    return rgb
