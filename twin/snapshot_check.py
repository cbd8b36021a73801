"""Checks of a snapshot read from bytes: every header field's type and range, every array's shape.

Snapshots arrive from uploads and from the store, so they are input like any other: a snapshot
that passes :func:`check_snapshot` has env options within :data:`twin.env_config.OPTION_RANGES`,
at most :data:`twin.env_config.MAX_PART_SLOTS` part slots, fill arrays of one row per slot and
finite numbers everywhere, so building its env, restoring it and drawing its thumbnail cannot
fail on its shape or run without bound. Each refusal names the field and what is allowed.
"""

from __future__ import annotations

import json
import math
import numbers
import re
from typing import Any

import numpy as np

from twin.env_config import MAX_PART_SLOTS, OPTION_RANGES, EnvConfigError, check_options
from twin.errors import TwinError

SNAPSHOT_VERSION = 1
MAX_SNAPSHOT_BYTES = 200_000_000  # all arrays of one snapshot, uncompressed
MAX_ARRAY_BYTES = 128_000_000  # one array (a 5M-point float64 cloud is 120 MB)
MAX_HEADER_BYTES = 1_000_000  # the JSON header
MAX_MJ_STATE = 100_000  # values of MuJoCo's integration state
MAX_EXTRA_ARRAYS = 32
MAX_ESTIMATES = 1000
_NAME = re.compile(r"[A-Za-z0-9_.\-]{1,64}")
CLOUD_NAMES = ("cloud", "points", "point_cloud")


class SnapshotError(TwinError, ValueError):
    """A snapshot is malformed or does not fit the env it is loaded into."""


def parse_header(array: np.ndarray | None) -> dict[str, Any]:
    """The snapshot's JSON header (a uint8 array), its scalar fields type- and range-checked."""
    if array is None:
        raise SnapshotError("not a twin snapshot: it has no header array")
    if array.dtype != np.uint8 or array.ndim != 1 or array.size > MAX_HEADER_BYTES:
        raise SnapshotError(
            f"snapshot header must be 1-D uint8 JSON of at most {MAX_HEADER_BYTES:,} bytes"
        )
    try:
        header = json.loads(array.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise SnapshotError(f"snapshot header is not JSON ({str(exc)[:120]})") from None
    if not isinstance(header, dict):
        raise SnapshotError("snapshot header must be a JSON object")
    if header.get("version") != SNAPSHOT_VERSION:
        raise SnapshotError(
            f"snapshot version {str(header.get('version'))[:20]} is not supported "
            f"(this build reads version {SNAPSHOT_VERSION})"
        )
    extra = header.get("extra_arrays", [])
    if not isinstance(extra, list) or len(extra) > MAX_EXTRA_ARRAYS:
        raise SnapshotError(
            f"snapshot extra_arrays must be a list of at most {MAX_EXTRA_ARRAYS} names"
        )
    if not all(isinstance(k, str) and _NAME.fullmatch(k) for k in extra):
        raise SnapshotError("snapshot extra_arrays names must be 1-64 of A-Z a-z 0-9 _ . -")
    meta = header.get("meta", {})
    if not isinstance(meta, dict):
        raise SnapshotError("snapshot meta must be a JSON object")
    if not isinstance(header.get("dense_reward"), bool):
        raise SnapshotError("snapshot dense_reward must be true or false")
    if not isinstance(header.get("config"), dict):
        raise SnapshotError("snapshot config must be a JSON object")
    return {
        "config": header["config"],
        "fill_seed": _int(header, "fill_seed", 0, 2**64 - 1),
        "target": _int(header, "target", 0, MAX_PART_SLOTS - 1),
        "step": _int(header, "step", 0, int(OPTION_RANGES["max_steps"].hi)),
        "dense_reward": header["dense_reward"],
        "last_potential": _float(header, "last_potential", 1e6),
        "meta": meta,
        "extra_arrays": extra,
    }


def check_snapshot(snapshot) -> None:
    """Refuse a snapshot whose config, arrays or meta an env could not use (SnapshotError)."""
    config = snapshot.config
    scene = config.get("scene")
    if not isinstance(scene, dict):
        raise SnapshotError("snapshot config.scene must be a JSON object")
    parts = scene.get("parts")
    if not isinstance(parts, list) or not 1 <= len(parts) <= MAX_PART_SLOTS:
        raise SnapshotError(f"snapshot config.scene.parts must list 1..{MAX_PART_SLOTS} part slots")
    if not all(isinstance(p, str) and 1 <= len(p) <= 64 and p.isprintable() for p in parts):
        raise SnapshotError("snapshot part names must be 1-64 printable characters")
    if not isinstance(scene.get("carrier", ""), str) or len(scene.get("carrier", "")) > 64:
        raise SnapshotError("snapshot config.scene.carrier must be a carrier name")
    _float(scene, "friction", 5.0, lo=0.01, default=0.6, where="config.scene.")
    try:
        check_options(config)
    except EnvConfigError as exc:
        raise SnapshotError(f"snapshot config: {exc}") from None
    n = len(parts)
    if snapshot.target >= n:
        raise SnapshotError(
            f"snapshot target must be a part slot in [0, {n - 1}] (got {snapshot.target})"
        )
    if snapshot.step > config.get("max_steps", snapshot.step):
        raise SnapshotError(f"snapshot step {snapshot.step} is past its max_steps")
    for name, shape, kinds in (
        ("fill_qpos", (n, 7), "f"),
        ("fill_in_bin", (n,), "biu"),
        ("fill_clearance", (n,), "f"),
        ("fill_grasp", (n, 7), "f"),
        ("estimate_offset", (3,), "f"),
        ("estimate_rotation", (3, 3), "f"),
        ("tcp_position", (3,), "f"),
        ("tcp_quaternion", (4,), "f"),
    ):
        _array(getattr(snapshot, name), name, shape, kinds)
    state = snapshot.mj_state
    if state.ndim != 1 or not 1 <= state.size <= MAX_MJ_STATE:
        raise SnapshotError(f"snapshot mj_state must be 1-D with 1..{MAX_MJ_STATE:,} values")
    _array(state, "mj_state", state.shape, "f")
    for name, arr in snapshot.arrays.items():
        if name in CLOUD_NAMES:
            if arr.ndim != 2 or arr.shape[1] < 3:
                raise SnapshotError(f"snapshot array {name} must be N×3 (got {arr.shape})")
            _array(arr, name, arr.shape, "f")
        elif name in ("estimate_poses", "truth_poses"):
            _array(arr, name, (-1, 4, 4), "f")
        elif arr.dtype.kind not in "biuf":
            raise SnapshotError(f"snapshot array {name!r} must be numeric (got {arr.dtype})")
    _check_meta(snapshot.meta)


def _check_meta(meta: dict[str, Any]) -> None:
    perception = meta.get("perception", {})
    if not isinstance(perception, dict):
        raise SnapshotError("snapshot meta.perception must be a JSON object")
    lists = {"meta.estimates": meta.get("estimates")}
    lists["meta.perception.estimates"] = perception.get("estimates")
    for where, estimates in lists.items():
        if estimates is None:
            continue
        if not isinstance(estimates, list) or len(estimates) > MAX_ESTIMATES:
            raise SnapshotError(f"snapshot {where} must be a list of at most {MAX_ESTIMATES}")
        for item in estimates:
            if not isinstance(item, dict):
                raise SnapshotError(f"snapshot {where} entries must be JSON objects")
            for key in ("confidence", "score"):
                if key in item:
                    _float(item, key, 1e6, where=f"{where}[].")


def _array(arr: np.ndarray, name: str, shape: tuple[int, ...], kinds: str) -> None:
    fits = arr.ndim == len(shape) and all(
        w < 0 or w == d for w, d in zip(shape, arr.shape, strict=True)
    )
    if not fits or arr.dtype.kind not in kinds:
        want = "×".join("N" if d < 0 else str(d) for d in shape)
        got = "×".join(map(str, arr.shape)) or "scalar"
        raise SnapshotError(
            f"snapshot array {name} must be {want} of kind {kinds!r} (got {got} {arr.dtype})"
        )
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise SnapshotError(f"snapshot array {name} holds NaN or infinite values")


def _int(header: dict[str, Any], key: str, lo: int, hi: int) -> int:
    value = header.get(key)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise SnapshotError(
            f"snapshot {key} must be an integer in [{lo}, {hi}] (got {str(value)[:40]})"
        )
    return int(value)


def _float(
    d: dict[str, Any], key: str, hi: float, *, lo: float | None = None, default=None, where=""
) -> float:
    value = d.get(key, default)
    lo = -hi if lo is None else lo
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real)
    if not ok or not math.isfinite(value) or not lo <= value <= hi:
        raise SnapshotError(
            f"snapshot {where}{key} must be a number in [{lo:g}, {hi:g}] (got {str(value)[:40]})"
        )
    return float(value)
