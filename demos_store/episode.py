"""The Episode model and its wire format: one self-describing blob, on disk and on the wire.

Layout (all integers little-endian)::

    offset  size  field
    0       8     magic  b"\\x89AVEP\\r\\n\\n"   (catches text-mode and truncation damage early)
    8       2     format version (u16, currently 1)
    10      2     flags (u16, must be 0)
    12      4     header length H (u32), a multiple of 8
    16      8     payload length P (u64)
    24      H     UTF-8 JSON header, space padded: {"meta": {...}, "arrays": {name: spec}}
    24+H    P     raw array bytes, C order, each array 8-byte aligned, zero padded
    24+H+P  4     CRC-32 (zlib/IEEE) of every byte before it, u32

An array spec is ``{"dtype": "<f4", "shape": [...], "offset": n}`` with ``offset`` relative to
the payload start. ``decode`` checks the envelope, the checksum, then every field; anything
wrong raises :class:`EpisodeFormatError` and nothing else.

Why CRC-32 and not a cryptographic hash: the trailer guards against accidental damage (a torn
file, a truncated transfer, a flipped bit), which CRC-32 catches at 5 GB/s where SHA-256 runs
at 1.7 GB/s and would be the biggest cost of streaming an episode. Identity is the episode id;
the store compares content byte for byte when an id arrives twice. Authenticity on the network
is the transport's job (Zenoh TLS and access control), not the file format's.
"""

from __future__ import annotations

import json
import math
import struct
import time
import uuid
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from demos_store.contract import (
    ARRAYS,
    DTYPES,
    ID_RE,
    LABELS,
    META_KEYS,
    MODES,
    SCHEMA_VERSION,
    STATUSES,
    fail,
    validate_arrays,
    validate_meta,
)
from demos_store.errors import EpisodeFormatError

__all__ = [
    "ARRAYS",
    "ID_RE",
    "LABELS",
    "META_KEYS",
    "MODES",
    "SCHEMA_VERSION",
    "STATUSES",
    "Episode",
    "blob_checksum",
    "check_envelope",
    "decode",
    "encode",
    "read_meta",
]

MAGIC = b"\x89AVEP\r\n\n"
FORMAT_VERSION = 1
MAX_HEADER = 1 << 20
_PREFIX = struct.Struct("<8sHHIQ")
_TRAILER = struct.Struct("<I")
_ZEROS = bytes(8)


@dataclass(eq=False)
class Episode:
    """One recorded episode of T steps; arrays are coerced to the contract dtypes and checked.

    ``observations`` has T+1 rows (the last is the observation after the final step), every
    other per-step array has T rows. ``return_`` defaults to the sum of rewards; ``status`` in
    a stored episode is overlaid from the store (the review happens after recording).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    labels: np.ndarray
    wall_time: np.ndarray
    input_latency: np.ndarray
    mj_state: np.ndarray
    mode: str
    operator: str = ""
    input_device: str = ""
    scene_id: str | None = None
    fault_id: str | None = None
    policy_version: str | None = None
    success: bool = False
    return_: float | None = None
    status: str = "pending"
    id: str = field(default_factory=lambda: uuid.uuid4().hex)
    schema_version: int = SCHEMA_VERSION
    created_at: float = field(default_factory=time.time)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.return_ is None:
            self._coerce()
            self.return_ = float(np.sum(self.rewards, dtype=np.float64))
        self.validate()

    def _coerce(self) -> None:
        for name, (dtype, _) in ARRAYS.items():
            value = getattr(self, name)
            if (
                type(value) is np.ndarray
                and value.dtype == DTYPES[name]
                and value.flags.c_contiguous
            ):
                continue
            try:
                setattr(self, name, np.ascontiguousarray(value, dtype=DTYPES[name]))
            except (TypeError, ValueError) as exc:
                raise EpisodeFormatError(f"{name}: cannot be read as {dtype}: {exc}") from exc

    @property
    def n_steps(self) -> int:
        """T, the number of actions taken."""
        return int(self.actions.shape[0])

    @property
    def next_observations(self) -> np.ndarray:
        """Observation after each step (rows 1..T of ``observations``)."""
        return self.observations[1:]

    @property
    def duration(self) -> float:
        """Wall-clock seconds from the first to the last step (operator effort)."""
        return float(self.wall_time[-1] - self.wall_time[0])

    def meta(self) -> dict[str, Any]:
        """The JSON metadata, keyed as in the wire header."""
        return {
            "id": self.id,
            "mode": self.mode,
            "scene_id": self.scene_id,
            "fault_id": self.fault_id,
            "operator": self.operator,
            "input_device": self.input_device,
            "policy_version": self.policy_version,
            "success": self.success,
            "return": self.return_,
            "status": self.status,
            "schema_version": self.schema_version,
            "created_at": self.created_at,
            "extra": self.extra,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step arrays by contract name."""
        return {name: getattr(self, name) for name in ARRAYS}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Episode):
            return NotImplemented
        if self.meta() != other.meta():
            return False
        mine, theirs = self.arrays(), other.arrays()
        return all(
            mine[n].shape == theirs[n].shape and np.array_equal(mine[n], theirs[n]) for n in ARRAYS
        )

    def validate(self) -> None:
        """Coerce arrays to the contract dtypes; raise EpisodeFormatError on any violation."""
        self._coerce()
        validate_meta(self.meta())
        validate_arrays(self)


def encode(episode: Episode) -> bytes:
    """Serialize a validated episode to its blob (same bytes for the file and the wire)."""
    episode.validate()
    specs: dict[str, dict[str, Any]] = {}
    chunks: list[Any] = [b"", b""]  # prefix and header, filled in below
    offset = 0
    for name, (dtype, _) in ARRAYS.items():
        arr = getattr(episode, name)  # validate() made it contiguous with the contract dtype
        specs[name] = {"dtype": dtype, "shape": list(arr.shape), "offset": offset}
        chunks.append(arr.reshape(-1).view(np.uint8))
        pad = -arr.nbytes % 8
        if pad:
            chunks.append(_ZEROS[:pad])
        offset += arr.nbytes + pad
    header = json.dumps(
        {"meta": episode.meta(), "arrays": specs}, allow_nan=False, separators=(",", ":")
    ).encode()
    chunks[1] = header + b" " * (-len(header) % 8)
    chunks[0] = _PREFIX.pack(MAGIC, FORMAT_VERSION, 0, len(chunks[1]), offset)
    crc = 0
    for chunk in chunks:  # checksum the pieces, then copy them once
        crc = zlib.crc32(chunk, crc)
    chunks.append(_TRAILER.pack(crc))
    return b"".join(chunks)


def blob_checksum(blob: bytes) -> str:
    """The blob's own CRC-32 trailer as 8 hex digits (recorded by the store per episode)."""
    return f"{_TRAILER.unpack_from(blob, len(blob) - _TRAILER.size)[0]:08x}"


def check_envelope(blob: bytes) -> tuple[int, int]:
    """Check magic, lengths and checksum; return (header_len, payload_len)."""
    if not isinstance(blob, bytes | bytearray | memoryview):
        fail(f"an episode blob must be bytes, got {type(blob).__name__}")
    blob = bytes(blob)
    minimum = _PREFIX.size + _TRAILER.size
    if len(blob) < minimum:
        fail(f"truncated episode: {len(blob)} bytes, the smallest valid blob has {minimum}")
    magic, version, flags, header_len, payload_len = _PREFIX.unpack_from(blob)
    if magic != MAGIC:
        fail("not an AV Studio episode (bad magic bytes)")
    if version != FORMAT_VERSION:
        fail(f"episode format version {version} is unknown (supported: {FORMAT_VERSION})")
    if flags != 0:
        fail(f"episode flags {flags:#x} are unknown to this build")
    if header_len > MAX_HEADER or header_len % 8:
        fail(f"episode header length {header_len} is invalid")
    expected = _PREFIX.size + header_len + payload_len + _TRAILER.size
    if len(blob) < expected:
        fail(f"truncated episode: {len(blob)} of {expected} bytes (interrupted transfer?)")
    if len(blob) > expected:
        fail(f"episode has {len(blob) - expected} trailing bytes after the checksum")
    (stored,) = _TRAILER.unpack_from(blob, expected - _TRAILER.size)
    if zlib.crc32(memoryview(blob)[: -_TRAILER.size]) != stored:
        fail("episode checksum mismatch: the blob is corrupted")
    return header_len, payload_len


def read_meta(path: str | Path) -> dict[str, Any]:
    """An episode file's metadata from its header alone (no payload read, no checksum):
    cheap enough to scan a whole store for statistics; never for training data."""
    with open(path, "rb") as handle:
        prefix = handle.read(_PREFIX.size)
        if len(prefix) < _PREFIX.size:
            fail(f"{path}: truncated episode header")
        magic, version, _, header_len, _ = _PREFIX.unpack(prefix)
        if magic != MAGIC or version != FORMAT_VERSION or header_len > MAX_HEADER:
            fail(f"{path}: not an episode file of format {FORMAT_VERSION}")
        header = handle.read(header_len)
    try:
        meta = json.loads(header.decode("utf-8"))["meta"]
    except (UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise EpisodeFormatError(f"{path}: episode header is not valid: {exc}") from exc
    if not isinstance(meta, dict):
        fail(f"{path}: episode header's meta is not an object")
    return meta


def decode(blob: bytes) -> Episode:
    """Parse and validate a blob; any defect raises EpisodeFormatError with the reason."""
    try:
        return _decode(bytes(blob) if not isinstance(blob, bytes) else blob)
    except EpisodeFormatError:
        raise
    except Exception as exc:  # the contract: one error type, whatever the input
        raise EpisodeFormatError(f"malformed episode: {type(exc).__name__}: {exc}") from exc


def _decode(blob: bytes) -> Episode:
    header_len, payload_len = check_envelope(blob)
    start = _PREFIX.size
    try:
        header = json.loads(blob[start : start + header_len].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EpisodeFormatError(f"episode header is not valid JSON: {exc}") from exc
    if not isinstance(header, dict) or set(header) != {"meta", "arrays"}:
        fail("episode header must be an object with exactly 'meta' and 'arrays'")
    meta, specs = header["meta"], header["arrays"]
    validate_meta(meta)
    if not isinstance(specs, dict) or set(specs) != set(ARRAYS):
        fail(f"episode arrays must be exactly {sorted(ARRAYS)}")
    # One copy into a writable buffer; the arrays are views into it (the caller may modify them).
    payload = bytearray(memoryview(blob)[start + header_len : start + header_len + payload_len])
    episode = object.__new__(Episode)  # fields are checked here, not re-coerced in __init__
    for name in ARRAYS:
        setattr(episode, name, _read_array(name, specs[name], payload))
    for key in META_KEYS:
        setattr(episode, "return_" if key == "return" else key, meta[key])
    episode.return_ = float(meta["return"])
    episode.created_at = float(meta["created_at"])
    validate_arrays(episode)
    return episode


def _read_array(name: str, spec: Any, payload: bytearray) -> np.ndarray:
    dtype, ndim = ARRAYS[name]
    if not isinstance(spec, dict) or set(spec) != {"dtype", "shape", "offset"}:
        fail(f"array spec of {name} must have exactly dtype, shape, offset")
    if spec["dtype"] != dtype:
        fail(f"{name} has dtype {spec['dtype']!r}, the contract says {dtype!r}")
    shape, offset = spec["shape"], spec["offset"]
    if (
        not isinstance(shape, list)
        or len(shape) != ndim
        or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
    ):
        fail(f"{name} has an invalid shape {shape!r} (expected {ndim} non-negative ints)")
    if isinstance(offset, bool) or not isinstance(offset, int) or offset < 0 or offset % 8:
        fail(f"{name} has an invalid offset {offset!r}")
    count = math.prod(shape)
    nbytes = count * DTYPES[name].itemsize
    if offset + nbytes > len(payload):
        fail(f"{name} ({nbytes} bytes at {offset}) runs past the payload ({len(payload)} bytes)")
    return np.frombuffer(payload, dtype=DTYPES[name], count=count, offset=offset).reshape(shape)
