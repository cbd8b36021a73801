"""Reading an untrusted ``.npz`` so that it cannot allocate more than it is allowed to.

``np.load`` trusts the file: a 1 MB upload holding one compressed 1 GiB array of zeros makes
the process allocate the full GiB, and a zip directory with millions of entries is read whole.
:func:`read_npz` checks, before anything is decompressed: the zip directory's entry count and
size, each member's kind (``.npy`` only, stored or deflated, no encryption), each member's
``.npy`` header (shape and dtype; numeric dtypes only, never objects) against a per-member
cap and against the zip entry's declared uncompressed size, and the sum of all members against
a total cap (zip bombs). Then it reads exactly the declared bytes and no more.
"""

from __future__ import annotations

import io
import math
import struct
import zipfile

import numpy as np

from twin.errors import TwinError

MAX_MEMBERS = 64
_EOCD = b"PK\x05\x06"
_ZIP64_LOCATOR = b"PK\x06\x07"
_NUMERIC = "biufc"  # bool, signed, unsigned, float, complex


class NpzError(TwinError, ValueError):
    """An npz is malformed or larger than allowed; the message says which member and why."""


def read_npz(
    blob: bytes, *, max_member_bytes: int, max_total_bytes: int, max_members: int = MAX_MEMBERS
) -> dict[str, np.ndarray]:
    """The arrays of an npz blob (name without ``.npy``), each checked before it is read."""
    _check_directory(blob, max_members)
    try:
        zf = zipfile.ZipFile(io.BytesIO(blob))
        infos = zf.infolist()
    except Exception as exc:  # BadZipFile, NotImplementedError (odd versions), struct errors...
        raise NpzError(f"not a readable npz ({_first_line(exc)})") from None
    if len(infos) > max_members:
        raise NpzError(f"the npz holds {len(infos)} members; at most {max_members} are allowed")
    total = 0
    for info in infos:
        if not info.filename.endswith(".npy") or "/" in info.filename:
            raise NpzError(f"member {info.filename[:80]!r} is not a top-level .npy array")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise NpzError(f"member {info.filename!r} is neither stored nor deflated")
        if info.flag_bits & 0x1:
            raise NpzError(f"member {info.filename!r} is encrypted")
        if info.file_size > max_member_bytes + 65536:  # + the .npy header
            what = f"member {info.filename[:-4]!r}"
            raise NpzError(_too_big(what, info.file_size, max_member_bytes))
        total += info.file_size
        if total > max_total_bytes:
            raise NpzError(_too_big("the npz's members together", total, max_total_bytes))
    names = [info.filename[:-4] for info in infos]
    if len(set(names)) != len(names):
        raise NpzError("the npz names a member twice")
    out = {}
    with zf:
        for info, name in zip(infos, names, strict=True):
            out[name] = _read_member(zf, info, name, max_member_bytes)
    return out


def _check_directory(blob: bytes, max_members: int) -> None:
    """Refuse a zip whose central directory is larger than ``max_members`` entries need."""
    at = blob.rfind(_EOCD, max(0, len(blob) - 22 - 65535))
    if at < 0 or len(blob) - at < 22:
        raise NpzError("not a readable npz (no zip directory at its end)")
    if blob.rfind(_ZIP64_LOCATOR, max(0, at - 20), at) >= 0:
        raise NpzError("zip64 npz files are not accepted (no snapshot needs one)")
    _, _, _, entries, cd_size, _, _ = struct.unpack("<4HIIH", blob[at + 4 : at + 22])
    if entries > max_members or cd_size > max_members * 1024:
        raise NpzError(f"the npz lists {entries} members; at most {max_members} are allowed")


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, cap: int) -> np.ndarray:
    try:
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise NpzError(f"member {name!r} is .npy version {version}, not 1.0 or 2.0")
            header = f.tell()
            if dtype.hasobject or dtype.fields is not None or dtype.kind not in _NUMERIC:
                raise NpzError(f"member {name!r} has dtype {dtype}; only numeric arrays are read")
            if any(d < 0 for d in shape):
                raise NpzError(f"member {name!r} has a negative dimension in {shape}")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes > cap:
                raise NpzError(_too_big(f"member {name!r} {shape} {dtype}", nbytes, cap))
            if header + nbytes != info.file_size:
                raise NpzError(
                    f"member {name!r} declares {nbytes:,} bytes of data but its zip entry "
                    f"holds {info.file_size - header:,}"
                )
            buf = bytearray(nbytes)
            view, got = memoryview(buf), 0
            while got < nbytes:
                n = f.readinto(view[got:])
                if not n:
                    raise NpzError(f"member {name!r} ends after {got:,} of {nbytes:,} bytes")
                got += n
            if f.read(1):
                raise NpzError(f"member {name!r} holds more than its header declares")
    except NpzError:
        raise
    except Exception as exc:  # zlib, zipfile (bad CRC), numpy header parsing: all malformed input
        raise NpzError(f"member {name!r} is not a readable .npy ({_first_line(exc)})") from None
    array = np.frombuffer(buf, dtype=dtype, count=math.prod(shape))
    if fortran:
        return array.reshape(shape[::-1]).transpose()
    return array.reshape(shape)


def _too_big(what: str, nbytes: int, cap: int) -> str:
    return f"{what} is {nbytes / 1e6:,.1f} MB uncompressed; at most {cap / 1e6:,.1f} MB is allowed"


def _first_line(exc: BaseException) -> str:
    text = str(exc).splitlines()[0][:200] if str(exc) else ""
    return text or type(exc).__name__
