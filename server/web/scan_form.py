"""The multipart form of a scan (``POST /api/scenes``, ``POST /api/perceive``), checked once.

One set of field declarations and one check for both routes, so an upload and a perceive call
accept and refuse the same inputs with the same messages (422 for anything unusable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from fastapi import File, Form, UploadFile

from server.core.errors import Invalid
from server.core.scan_perception import ScanOptions

SCAN_SUFFIXES = (".ply", ".pcd", ".png")

DepthScale = Annotated[float | None, Form(gt=0, description="metres per depth PNG unit")]
Intrinsics = Annotated[str | None, Form(description="fx,fy,cx,cy")]
Models = Annotated[
    list[str] | None,
    Form(
        description="NAME=builtin, NAME=<built-in part> or NAME=<file in <data-dir>/models/>"
        "[:m|cm|mm|in], repeatable"
    ),
]
BinMode = Annotated[
    Literal["auto", "planes", "none"],
    Form(
        alias="bin",
        description="unknown container: auto (found from its walls), planes (the old "
        "large-plane removal), none",
    ),
]
BinModel = Annotated[
    str | None,
    Form(description="container mesh FILE[:unit] in <data-dir>/models/ (inner floor centre)"),
]
Roi = Annotated[
    str | None,
    Form(description="crop: pixels u0,v0,u1,v1 or a camera-frame box x0,y0,z0,x1,y1,z1 (m)"),
]
Color = Annotated[
    UploadFile | None,
    File(description="colour PNG/JPEG aligned with a depth PNG: splits touching parts"),
]


@dataclass
class Scan:
    data: bytes
    shown: str  # the client's file name, printable and short (for messages and meta)
    suffix: str


def parse_intrinsics(text: str | None) -> tuple[float, float, float, float] | None:
    if not text:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or min(values[:2]) <= 0:
        raise Invalid(f"intrinsics must be 'fx,fy,cx,cy' with fx, fy > 0, got {text[:80]!r}")
    return values  # type: ignore[return-value]


async def read_scan(file: UploadFile, suffixes: tuple[str, ...], what: str = "upload") -> Scan:
    shown = "".join(c for c in Path(file.filename or "").name if c.isprintable())[:128]
    suffix = Path(shown).suffix.lower()
    if suffix not in suffixes:
        raise Invalid(f"file {shown!r}: {what} one of {', '.join(suffixes)}")
    data = await file.read()
    if not data:
        raise Invalid("the uploaded file is empty")
    return Scan(data, shown, suffix)


async def scan_options(
    scan: Scan,
    *,
    depth_scale: float | None,
    intrinsics: str | None,
    bin_mode: str,
    bin_model: str | None,
    roi: str | None,
    color: UploadFile | None,
    **extra,
) -> ScanOptions:
    """The checked options of a cloud / depth-image scan (`ScanOptions`)."""
    k = parse_intrinsics(intrinsics)
    colour = await color.read() if color is not None else None
    if colour is not None and (scan.suffix != ".png" or not colour):
        raise Invalid("a colour image goes with a depth .png (aligned with it), and not empty")
    return ScanOptions(
        depth_scale=depth_scale,
        intrinsics=k,
        bin_mode=bin_mode,
        bin_model=bin_model.strip() if bin_model and bin_model.strip() else None,
        roi=roi.strip() if roi and roi.strip() else None,
        color=colour,
        **extra,
    )
