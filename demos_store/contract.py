"""What a valid episode is: its arrays, its metadata fields and the rules they obey.

Kept apart from the wire format so the rules read in one place; ``Episode.validate`` and
``decode`` both apply them, and every violation raises :class:`EpisodeFormatError` with a
message naming the field and the fix.
"""

from __future__ import annotations

import json
import math
import re
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from demos_store.errors import EpisodeFormatError

if TYPE_CHECKING:
    from demos_store.episode import Episode

SCHEMA_VERSION = 1
SUPPORTED_SCHEMA_VERSIONS = frozenset({1})
MODES = ("vr", "av", "rollout")
STATUSES = ("pending", "accepted", "rejected")
LABELS = {"demo": -1, "robot": 0, "intervention": 1, "pre_intervention": -10}
ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,128}$")
MAX_TEXT = 256

LABEL_OK = np.zeros(256, dtype=bool)
LABEL_OK[np.array([-1, 0, 1, -10], dtype=np.int8).view(np.uint8)] = True
# name -> (little-endian dtype, ndim), in payload order; shape rules in check_arrays below.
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
DTYPES = {name: np.dtype(dtype) for name, (dtype, _) in ARRAYS.items()}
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


def fail(msg: str) -> NoReturn:
    raise EpisodeFormatError(msg)


def _check_text(meta: dict[str, Any], key: str, *, optional: bool, is_id: bool) -> None:
    value = meta[key]
    if value is None and optional:
        return
    if not isinstance(value, str):
        fail(f"metadata '{key}' must be a string{' or null' if optional else ''}, got {value!r}")
    if is_id and not ID_RE.match(value):
        fail(f"metadata '{key}'={value!r} is not a valid id (1-128 of A-Z a-z 0-9 _ -)")
    if len(value) > MAX_TEXT:
        fail(f"metadata '{key}' is longer than {MAX_TEXT} characters")


def validate_meta(meta: Any) -> None:
    """Check the metadata dict exactly as found in a header (keys, types, values)."""
    if not isinstance(meta, dict):
        fail("header 'meta' must be a JSON object")
    missing = [k for k in META_KEYS if k not in meta]
    unknown = sorted(set(meta) - set(META_KEYS))
    if missing:
        fail(f"metadata is missing {missing}")
    if unknown:
        fail(f"unknown metadata fields {unknown}: put custom data under 'extra'")
    _check_text(meta, "id", optional=False, is_id=True)
    for key in ("scene_id", "fault_id"):
        _check_text(meta, key, optional=True, is_id=True)
    for key in ("operator", "input_device"):
        _check_text(meta, key, optional=False, is_id=False)
    _check_text(meta, "policy_version", optional=True, is_id=False)
    if meta["mode"] not in MODES:
        fail(f"metadata 'mode'={meta['mode']!r}: must be one of {list(MODES)}")
    if meta["status"] not in STATUSES:
        fail(f"metadata 'status'={meta['status']!r}: must be one of {list(STATUSES)}")
    if not isinstance(meta["success"], bool):
        fail(f"metadata 'success' must be true or false, got {meta['success']!r}")
    version = meta["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        fail(f"metadata 'schema_version' must be an integer, got {version!r}")
    if version not in SUPPORTED_SCHEMA_VERSIONS:
        fail(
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
            fail(f"metadata '{key}' must be a finite number, got {value!r}")
    if not isinstance(meta["extra"], dict):
        fail("metadata 'extra' must be a JSON object")
    if not meta["extra"]:
        return
    try:
        json.dumps(meta["extra"], allow_nan=False)
    except (TypeError, ValueError) as exc:
        fail(f"metadata 'extra' is not plain JSON: {exc}")


def validate_arrays(ep: Episode) -> None:
    """Check shapes, values and the return of arrays already in their contract dtypes."""
    with np.errstate(over="ignore", invalid="ignore"):
        _check_arrays(ep)


def _check_arrays(ep: Episode) -> None:
    for name, (_, ndim) in ARRAYS.items():
        if getattr(ep, name).ndim != ndim:
            fail(f"{name} must have {ndim} dimensions, has shape {getattr(ep, name).shape}")
    steps = ep.actions.shape[0]
    if steps < 1:
        fail("an episode needs at least one step (actions has 0 rows)")
    if ep.observations.shape[0] != steps + 1:
        fail(
            f"observations has {ep.observations.shape[0]} rows, expected T+1 = {steps + 1} "
            "(include the observation after the last step)"
        )
    for name in ("rewards", "terminations", "truncations", "labels", "wall_time", "input_latency"):
        if getattr(ep, name).shape[0] != steps:
            fail(f"{name} has {getattr(ep, name).shape[0]} rows, expected T = {steps}")
    if ep.mj_state.shape[0] != steps:
        fail(f"mj_state has {ep.mj_state.shape[0]} rows, expected T = {steps}")
    if ep.observations.shape[1] < 1 or ep.actions.shape[1] < 1:
        fail("observations and actions need at least one column")
    # A finite sum proves every element finite (NaN/inf propagate); only an overflowing sum
    # needs the element-wise check. One reduction per array keeps validation cheap.
    for name in ("observations", "wall_time", "mj_state"):
        arr = getattr(ep, name)
        if not np.isfinite(arr.sum()) and not np.isfinite(arr).all():
            fail(f"{name} contains NaN or infinity")
    if not np.abs(ep.actions).max() <= 1.0:  # also false for NaN
        if not np.isfinite(ep.actions).all():
            fail("actions contains NaN or infinity")
        fail("actions outside [-1, 1]: record actions in the env action space (clip first)")
    latency = ep.input_latency
    if not np.isfinite(latency.sum()):
        fail("input_latency contains NaN or infinity")
    if latency.min() < 0:
        fail("input_latency has negative values")
    for name in ("terminations", "truncations"):
        raw = getattr(ep, name).view(np.uint8)
        if raw[:-1].any():  # earlier bytes must all be 0, so only the last needs the 0/1 test
            fail(f"{name} is set before the last step: an episode ends at its first done")
        if raw[-1] > 1:
            fail(f"{name} holds bytes other than 0/1")
    ok = LABEL_OK[ep.labels.view(np.uint8)]
    if not ok.all():
        fail(f"labels contain {sorted(set(ep.labels[~ok].tolist()))}; allowed {LABELS}")
    total = float(np.sum(ep.rewards, dtype=np.float64))
    if not math.isfinite(total):
        fail("rewards contains NaN or infinity")
    if ep.return_ is None:
        fail("metadata 'return' is missing")
    error = abs(float(ep.return_) - total)
    if error > 1e-4 and error > 1e-4 * float(np.sum(np.abs(ep.rewards), dtype=np.float64)):
        fail(f"metadata 'return'={ep.return_} does not match the sum of rewards {total}")
