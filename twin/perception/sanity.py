"""Plausibility checks on inputs that parse but cannot be right.

A wrong depth scale, intrinsics for another resolution or a cloud in the wrong frame all
load without complaint and then give confident nonsense (a 0.001 scale on a 1/8000 m PNG put
the scene at 8 m and produced 56 "parts"). These checks refuse such input with a message that
names the problem and the likely fix.
"""

from __future__ import annotations

import math

import numpy as np

from twin.perception.errors import PerceptionError

WORKING_RANGE_M = (0.2, 3.0)  # where a bin-picking depth camera looks at its scene
# depth scales cameras write (metres per unit), most common first
COMMON_SCALES = (0.001, 0.0001, 1 / 8000, 1 / 4000, 1 / 5000, 0.0005, 0.00005, 1 / 16000)


def _scale_text(scale: float) -> str:
    """0.001 as "0.001", 1/8000 as "1/8000" (how camera vendors write them)."""
    inv = 1.0 / scale
    n = round(inv)
    if n > 1 and abs(inv - n) < 1e-6 * inv and not math.log10(n).is_integer():
        return f"1/{n}"
    return f"{scale:g}"


def suggest_scales(median_units: float) -> list[str]:
    """Common depth scales that put a median raw value inside the working range, best first."""
    lo, hi = WORKING_RANGE_M
    fits = [s for s in COMMON_SCALES if lo * 1.5 <= s * median_units <= hi / 1.5]
    fits.sort(key=lambda s: abs(math.log(s * median_units / 0.8)))
    return [_scale_text(s) for s in fits[:2]]


def check_depth_scale(raw: np.ndarray, scale: float) -> None:
    """Refuse a depth scale that puts the scene outside :data:`WORKING_RANGE_M`."""
    valid = raw[raw > 0]
    if valid.size == 0:
        return
    median_units = float(np.median(valid))
    at = median_units * scale
    lo, hi = WORKING_RANGE_M
    if lo <= at <= hi:
        return
    hint = suggest_scales(median_units)
    guess = f"; is the scale {' or '.join(hint)}?" if hint else ""
    raise PerceptionError(
        f"depth scale {_scale_text(scale)} puts the scene at {at:.3g} m: expected "
        f"{lo:g}-{hi:g} m{guess}"
    )


def check_cloud_range(points: np.ndarray, units: str) -> None:
    """Refuse a camera-frame cloud whose median depth is outside the working range."""
    z = float(np.median(points[:, 2]))
    lo, hi = WORKING_RANGE_M
    if lo <= z <= hi:
        return
    why = (
        "is the cloud in millimetres (--units mm)?"
        if z > hi
        else "is it in another frame than the camera's (a world/robot frame)? give extrinsics"
    )
    raise PerceptionError(
        f"the cloud's median depth is {z:.3g} m with units {units!r}: expected {lo:g}-{hi:g} m "
        f"from the camera; {why}"
    )


def check_camera_frame(points: np.ndarray, max_hidden: float = 0.25) -> None:
    """Refuse a cloud that no camera at the origin could have seen.

    A single view never holds points hidden behind other points along the camera's rays; a
    cloud in a world or robot frame, seen from that frame's origin, does (parts behind the
    floor). Points are projected through a virtual pinhole at the origin; a point more than
    2 cm (and 3 %) behind the nearest point of its cell is hidden.
    """
    pts = points[points[:, 2] > 0]
    if len(pts) < 1000:
        return
    u, v = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
    area = max(float(np.ptp(u) * np.ptp(v)), 1e-12)
    cell = math.sqrt(area * 4.0 / len(pts))  # about four points a cell
    iu = np.floor((u - u.min()) / cell).astype(np.int64)
    iv = np.floor((v - v.min()) / cell).astype(np.int64)
    key = iv * (int(iu.max()) + 1) + iu
    nearest = np.full(int(key.max()) + 1, np.inf)
    np.minimum.at(nearest, key, pts[:, 2])
    z0 = nearest[key]
    hidden = float(np.mean(pts[:, 2] > z0 + np.maximum(0.02, 0.03 * z0)))
    if hidden > max_hidden:
        raise PerceptionError(
            f"{hidden:.0%} of the points lie hidden behind other points as seen from the origin: "
            "the cloud is not in the camera frame (z forward from the camera); give the camera "
            "pose as extrinsics or transform the cloud into the camera frame first"
        )
