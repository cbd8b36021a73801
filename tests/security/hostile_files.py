"""Hostile upload files, each as small as the attack it reproduces (issue 13, items 3, 4, 8, 9).

Built in memory without ever holding what they claim to hold: the 1 GiB npz member and the
9000 × 9000 PNG are compressed as they are streamed, so the test process stays small too.
"""

from __future__ import annotations

import io
import struct
import zipfile
import zlib

import numpy as np

GIB = 2**30


def long_header_ply(line_bytes: int = 1200) -> bytes:
    """A 1.2 kB ASCII PLY whose comment line made open3d's RPly abort the process."""
    head = (
        f"ply\nformat ascii 1.0\ncomment {'A' * line_bytes}\nelement vertex 1\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    return head.encode() + b"0 0 0.7\n"


def huge_vertex_ply(vertices: int = 20_000_000) -> bytes:
    """A 122-byte binary PLY header that declares ``vertices`` points and holds none."""
    return (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {vertices}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode()


def bomb_png(width: int, height: int, *, rows: int | None = None) -> bytes:
    """A 16-bit greyscale PNG of zeros (IDAT streamed); ``rows=0`` leaves only the header."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    comp = zlib.compressobj(9)
    row = bytes(1 + 2 * width)  # filter byte + 16-bit pixels
    idat = b"".join(comp.compress(row) for _ in range(height if rows is None else rows))
    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", idat + comp.flush())
        + chunk(b"IEND", b"")
    )


def npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    header = {"descr": descr, "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue()


def with_zero_member(snapshot_blob: bytes, member: str = "mj_state", nbytes: int = GIB) -> bytes:
    """A valid snapshot npz whose ``member`` is ``nbytes`` of float64 zeros (about 1 MB)."""
    out = io.BytesIO()
    with (
        zipfile.ZipFile(io.BytesIO(snapshot_blob)) as src,
        zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst,
    ):
        for info in src.infolist():
            if info.filename != f"{member}.npy":
                dst.writestr(info.filename, src.read(info))
        with dst.open(f"{member}.npy", "w", force_zip64=True) as f:
            f.write(npy_header((nbytes // 8,)))
            zeros = bytes(2**22)
            for _ in range(nbytes // len(zeros)):
                f.write(zeros)
    return out.getvalue()


def lying_member(snapshot_blob: bytes, member: str = "mj_state", claim: int = 10**6) -> bytes:
    """A snapshot npz whose ``member`` header claims ``claim`` float64s but holds 8 bytes."""
    out = io.BytesIO()
    with (
        zipfile.ZipFile(io.BytesIO(snapshot_blob)) as src,
        zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst,
    ):
        for info in src.infolist():
            if info.filename != f"{member}.npy":
                dst.writestr(info.filename, src.read(info))
        dst.writestr(f"{member}.npy", npy_header((claim,)) + bytes(8))
    return out.getvalue()
