"""A top-view PNG of a snapshot: the bin, its parts and (if present) the captured cloud.

The fault queue shows it next to each fault. The view looks straight down the bin's z axis;
the cloud is drawn in grey (lighter = higher), twin parts in their class colour, estimated
poses (when the snapshot carries them) as dark outlines on top.
"""

from __future__ import annotations

import io

import numpy as np

from twin.parts import BUILTIN_PARTS
from twin.snapshot import Snapshot

_COLOURS = [(214, 120, 40), (60, 140, 210), (90, 180, 90), (200, 80, 160), (230, 200, 60)]


def top_view_png(snapshot: Snapshot, size: int = 256) -> bytes:
    """PNG bytes, ``size`` pixels wide, of the snapshot seen from above."""
    from PIL import Image, ImageDraw

    from twin.klt import KLT_4147
    from twin.perception.models import get_model
    from twin.perception.rebuild import CARRIERS
    from twin.rotations import quat_to_mat

    carrier = CARRIERS.get(snapshot.config["scene"].get("carrier"), KLT_4147)
    half_x, half_y = carrier.outer_length / 2 + 0.01, carrier.outer_width / 2 + 0.01
    width = int(size)
    height = max(round(size * half_y / half_x), 1)
    scale = width / (2 * half_x)

    def pix(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (xy[:, 0] + half_x) * scale, (half_y - xy[:, 1]) * scale

    image = np.full((height, width, 3), 245, np.uint8)
    cloud = snapshot.arrays.get("cloud")
    if cloud is not None and len(cloud):
        u, v = pix(cloud)
        z = cloud[:, 2]
        shade = np.clip(90 + 130 * (z - z.min()) / max(np.ptp(z), 1e-6), 0, 255).astype(np.uint8)
        ok = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        order = np.argsort(z[ok])  # higher points drawn last
        ui, vi = u[ok][order].astype(int), v[ok][order].astype(int)
        image[vi, ui] = shade[ok][order][:, None]
    names = list(snapshot.config["scene"]["parts"])
    classes = sorted(set(names))
    colour = {n: _COLOURS[i % len(_COLOURS)] for i, n in enumerate(classes)}
    for slot, name in enumerate(names):
        if not snapshot.fill_in_bin[slot] or name not in BUILTIN_PARTS:
            continue
        q = snapshot.fill_qpos[slot]
        pts = get_model(name).render_points @ quat_to_mat(q[3:]).T + q[:3]
        u, v = pix(pts)
        ok = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        ui, vi = u[ok].astype(int), v[ok].astype(int)
        image[vi, ui] = (0.35 * image[vi, ui] + 0.65 * np.array(colour[name])).astype(np.uint8)
    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img, "RGBA")
    hx, hy = carrier.half_inner
    ox, oy = carrier.outer_length / 2, carrier.outer_width / 2
    for ex, ey in ((ox, oy), (hx, hy)):
        u, v = pix(np.array([[-ex, ey], [ex, -ey]]))
        draw.rectangle([u[0], v[0], u[1], v[1]], outline=(30, 60, 130, 255), width=2)
    estimates = snapshot.meta.get("perception", {}).get("estimates", [])
    for est in estimates:
        lo, hi = (
            np.array(est["localization"]["bbox_min"]),
            np.array(est["localization"]["bbox_max"]),
        )
        u, v = pix(np.array([[lo[0], hi[1]], [hi[0], lo[1]]]))
        draw.rectangle([u[0], v[0], u[1], v[1]], outline=(20, 20, 20, 220), width=1)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()
