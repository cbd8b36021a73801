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
import re
import struct
import time
import uuid
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from demos_store.errors import EpisodeFormatError

MAGIC = b"\x89AVEP\r\n\n"
FORMAT_VERSION = 1
SCHEMA_VERSION = 1
SUPPORTED_SCHEMA_VERSIONS = frozenset({1})
MODES = ("vr", "av", "rollout")
STATUSES = ("pending", "accepted", "rejected")
LABELS = {"demo": -1, "robot": 0, "intervention": 1, "pre_intervention": -10}
ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,128}$")
MAX_HEADER = 1 << 20
MAX_TEXT = 256

_PREFIX = struct.Struct("<8sHHIQ")
_TRAILER = struct.Struct("<I")
_ZEROS = bytes(8)
_LABEL_OK = np.zeros(256, dtype=bool)
_LABEL_OK[np.array([-1, 0, 1, -10], dtype=np.int8).view(np.uint8)] = True
# name -> (dtype, ndim); the shape rules live in Episode.validate.
ARRAYS: dict[str, tuple[str, int]] = {
    "observations": ("<f4", 2),
    "actions": ("<f4", 2),
    "rewards": ("<f4", 1),
    "terminations": ("|b1", 1),
    "truncations": ("|b1", 1),
    "labels": ("|i1", 1),
    "wall_time": ("<f8", 1),
    "input_latency": ("<f4", 1),
    "mj_state": ("<f8", 2),
}
_DTYPES = {name: np.dtype(dtype) for name, (dtype, _) in ARRAYS.items()}
META_KEYS = (
    "id",
    "mode",
    "scene_id",
    "fault_id",
    "operator",
    "input_device",
    "policy_version",
    "success",
    "return",
    "status",
    "schema_version",
    "created_at",
    "extra",
)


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
                and value.dtype == _DTYPES[name]
                and value.flags.c_contiguous
            ):
                continue
            try:
                setattr(self, name, np.ascontiguousarray(value, dtype=_DTYPES[name]))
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
        _validate_meta(self.meta())
        _validate_arrays(self)


def _fail(msg: str) -> None:
    raise EpisodeFormatError(msg)


def _check_text(meta: dict[str, Any], key: str, *, optional: bool, is_id: bool) -> None:
    value = meta[key]
    if value is None and optional:
        return
    if not isinstance(value, str):
        _fail(f"metadata '{key}' must be a string{' or null' if optional else ''}, got {value!r}")
    if is_id and not ID_RE.match(value):
        _fail(f"metadata '{key}'={value!r} is not a valid id (1-128 of A-Z a-z 0-9 _ -)")
    if len(value) > MAX_TEXT:
        _fail(f"metadata '{key}' is longer than {MAX_TEXT} characters")


def _validate_meta(meta: Any) -> None:
    if not isinstance(meta, dict):
        _fail("header 'meta' must be a JSON object")
    missing = [k for k in META_KEYS if k not in meta]
    unknown = sorted(set(meta) - set(META_KEYS))
    if missing:
        _fail(f"metadata is missing {missing}")
    if unknown:
        _fail(f"unknown metadata fields {unknown}: put custom data under 'extra'")
    _check_text(meta, "id", optional=False, is_id=True)
    for key in ("scene_id", "fault_id"):
        _check_text(meta, key, optional=True, is_id=True)
    for key in ("operator", "input_device"):
        _check_text(meta, key, optional=False, is_id=False)
    _check_text(meta, "policy_version", optional=True, is_id=False)
    if meta["mode"] not in MODES:
        _fail(f"metadata 'mode'={meta['mode']!r}: must be one of {list(MODES)}")
    if meta["status"] not in STATUSES:
        _fail(f"metadata 'status'={meta['status']!r}: must be one of {list(STATUSES)}")
    if not isinstance(meta["success"], bool):
        _fail(f"metadata 'success' must be true or false, got {meta['success']!r}")
    version = meta["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        _fail(f"metadata 'schema_version' must be an integer, got {version!r}")
    if version not in SUPPORTED_SCHEMA_VERSIONS:
        _fail(
            f"episode schema version {version} is not supported by this build "
            f"(supports {sorted(SUPPORTED_SCHEMA_VERSIONS)}): upgrade avstudio"
        )
    for key in ("return", "created_at"):
        value = meta[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            _fail(f"metadata '{key}' must be a finite number, got {value!r}")
    if not isinstance(meta["extra"], dict):
        _fail("metadata 'extra' must be a JSON object")
    if not meta["extra"]:
        return
    try:
        json.dumps(meta["extra"], allow_nan=False)
    except (TypeError, ValueError) as exc:
        _fail(f"metadata 'extra' is not plain JSON: {exc}")


def _validate_arrays(ep: Episode) -> None:
    with np.errstate(over="ignore", invalid="ignore"):
        _check_arrays(ep)


def _check_arrays(ep: Episode) -> None:
    for name, (_, ndim) in ARRAYS.items():
        if getattr(ep, name).ndim != ndim:
            _fail(f"{name} must have {ndim} dimensions, has shape {getattr(ep, name).shape}")
    steps = ep.actions.shape[0]
    if steps < 1:
        _fail("an episode needs at least one step (actions has 0 rows)")
    if ep.observations.shape[0] != steps + 1:
        _fail(
            f"observations has {ep.observations.shape[0]} rows, expected T+1 = {steps + 1} "
            "(include the observation after the last step)"
        )
    for name in ("rewards", "terminations", "truncations", "labels", "wall_time", "input_latency"):
        if getattr(ep, name).shape[0] != steps:
            _fail(f"{name} has {getattr(ep, name).shape[0]} rows, expected T = {steps}")
    if ep.mj_state.shape[0] != steps:
        _fail(f"mj_state has {ep.mj_state.shape[0]} rows, expected T = {steps}")
    if ep.observations.shape[1] < 1 or ep.actions.shape[1] < 1:
        _fail("observations and actions need at least one column")
    # A finite sum proves every element finite (NaN/inf propagate); only an overflowing sum
    # needs the element-wise check. One reduction per array keeps validation cheap.
    for name in ("observations", "wall_time", "mj_state"):
        arr = getattr(ep, name)
        if not np.isfinite(arr.sum()) and not np.isfinite(arr).all():
            _fail(f"{name} contains NaN or infinity")
    if not np.abs(ep.actions).max() <= 1.0:  # also false for NaN
        if not np.isfinite(ep.actions).all():
            _fail("actions contains NaN or infinity")
        _fail("actions outside [-1, 1]: record actions in the env action space (clip first)")
    latency = ep.input_latency
    if not np.isfinite(latency.sum()):
        _fail("input_latency contains NaN or infinity")
    if latency.min() < 0:
        _fail("input_latency has negative values")
    for name in ("terminations", "truncations"):
        raw = getattr(ep, name).view(np.uint8)
        if raw[:-1].any():  # earlier bytes must all be 0, so only the last needs the 0/1 test
            _fail(f"{name} is set before the last step: an episode ends at its first done")
        if raw[-1] > 1:
            _fail(f"{name} holds bytes other than 0/1")
    ok = _LABEL_OK[ep.labels.view(np.uint8)]
    if not ok.all():
        _fail(f"labels contain {sorted(set(ep.labels[~ok].tolist()))}; allowed {LABELS}")
    total = float(np.sum(ep.rewards, dtype=np.float64))
    if not math.isfinite(total):
        _fail("rewards contains NaN or infinity")
    error = abs(float(ep.return_) - total)
    if error > 1e-4 and error > 1e-4 * float(np.sum(np.abs(ep.rewards), dtype=np.float64)):
        _fail(f"metadata 'return'={ep.return_} does not match the sum of rewards {total}")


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
        _fail(f"an episode blob must be bytes, got {type(blob).__name__}")
    blob = bytes(blob)
    minimum = _PREFIX.size + _TRAILER.size
    if len(blob) < minimum:
        _fail(f"truncated episode: {len(blob)} bytes, the smallest valid blob has {minimum}")
    magic, version, flags, header_len, payload_len = _PREFIX.unpack_from(blob)
    if magic != MAGIC:
        _fail("not an AV Studio episode (bad magic bytes)")
    if version != FORMAT_VERSION:
        _fail(f"episode format version {version} is unknown (supported: {FORMAT_VERSION})")
    if flags != 0:
        _fail(f"episode flags {flags:#x} are unknown to this build")
    if header_len > MAX_HEADER or header_len % 8:
        _fail(f"episode header length {header_len} is invalid")
    expected = _PREFIX.size + header_len + payload_len + _TRAILER.size
    if len(blob) < expected:
        _fail(f"truncated episode: {len(blob)} of {expected} bytes (interrupted transfer?)")
    if len(blob) > expected:
        _fail(f"episode has {len(blob) - expected} trailing bytes after the checksum")
    (stored,) = _TRAILER.unpack_from(blob, expected - _TRAILER.size)
    if zlib.crc32(memoryview(blob)[: -_TRAILER.size]) != stored:
        _fail("episode checksum mismatch: the blob is corrupted")
    return header_len, payload_len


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
        _fail("episode header must be an object with exactly 'meta' and 'arrays'")
    meta, specs = header["meta"], header["arrays"]
    _validate_meta(meta)
    if not isinstance(specs, dict) or set(specs) != set(ARRAYS):
        _fail(f"episode arrays must be exactly {sorted(ARRAYS)}")
    # One copy into a writable buffer; the arrays are views into it (the caller may modify them).
    payload = bytearray(memoryview(blob)[start + header_len : start + header_len + payload_len])
    episode = object.__new__(Episode)  # fields are checked here, not re-coerced in __init__
    for name in ARRAYS:
        setattr(episode, name, _read_array(name, specs[name], payload))
    for key in META_KEYS:
        setattr(episode, "return_" if key == "return" else key, meta[key])
    episode.return_ = float(meta["return"])
    episode.created_at = float(meta["created_at"])
    _validate_arrays(episode)
    return episode


def _read_array(name: str, spec: Any, payload: bytearray) -> np.ndarray:
    dtype, ndim = ARRAYS[name]
    if not isinstance(spec, dict) or set(spec) != {"dtype", "shape", "offset"}:
        _fail(f"array spec of {name} must have exactly dtype, shape, offset")
    if spec["dtype"] != dtype:
        _fail(f"{name} has dtype {spec['dtype']!r}, the contract says {dtype!r}")
    shape, offset = spec["shape"], spec["offset"]
    if (
        not isinstance(shape, list)
        or len(shape) != ndim
        or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
    ):
        _fail(f"{name} has an invalid shape {shape!r} (expected {ndim} non-negative ints)")
    if isinstance(offset, bool) or not isinstance(offset, int) or offset < 0 or offset % 8:
        _fail(f"{name} has an invalid offset {offset!r}")
    count = math.prod(shape)
    nbytes = count * _DTYPES[name].itemsize
    if offset + nbytes > len(payload):
        _fail(f"{name} ({nbytes} bytes at {offset}) runs past the payload ({len(payload)} bytes)")
    return np.frombuffer(payload, dtype=_DTYPES[name], count=count, offset=offset).reshape(shape)
