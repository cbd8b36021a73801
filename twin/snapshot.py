"""Scene snapshots: save the twin's state and load it back into an identical episode.

A snapshot holds the env configuration, the fill (every part's pose), the target and the
pose estimate the episode started from, the TCP pose and step count, and MuJoCo's full
integration state. Restored into an env with the same scene, it gives the same observation
and the same outcome for the same actions. It serializes to one ``.npz`` blob (``to_bytes``);
``arrays`` and ``meta`` carry what later stages add (point clouds, pose estimates).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from twin.fill import Fill
from twin.npz import NpzError, read_npz
from twin.snapshot_check import (
    MAX_ARRAY_BYTES,
    MAX_SNAPSHOT_BYTES,
    SNAPSHOT_VERSION,
    SnapshotError,
    check_snapshot,
    parse_header,
)

__all__ = ["SNAPSHOT_VERSION", "Snapshot", "SnapshotError"]
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass
class Snapshot:
    config: dict[str, Any]
    fill_qpos: np.ndarray
    fill_in_bin: np.ndarray
    fill_clearance: np.ndarray
    fill_grasp: np.ndarray
    fill_seed: int
    target: int
    estimate_offset: np.ndarray  # (3,) position noise of the target estimate
    estimate_rotation: np.ndarray  # (3, 3) rotation noise of the target estimate
    tcp_position: np.ndarray
    tcp_quaternion: np.ndarray
    step: int
    dense_reward: bool
    last_potential: float
    mj_state: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_env(cls, env) -> Snapshot:
        state = np.empty(mujoco.mj_stateSize(env.model, _STATE))
        mujoco.mj_getState(env.model, env.data, state, _STATE)
        fill = env.fill
        return cls(
            config=env.config.to_dict(),
            fill_qpos=fill.qpos.copy(),
            fill_in_bin=fill.in_bin.copy(),
            fill_clearance=fill.clearance.copy(),
            fill_grasp=fill.grasp.copy(),
            fill_seed=fill.seed,
            target=int(env.target),
            estimate_offset=env._est_noise[0].copy(),
            estimate_rotation=env._est_noise[1].copy(),
            tcp_position=np.array(env._p),
            tcp_quaternion=np.array(env._q),
            step=int(env._t),
            dense_reward=bool(env.dense_reward),
            last_potential=float(env._last_potential),
            mj_state=state,
        )

    def restore(self, env) -> None:
        """Put ``env`` into exactly this state (the env's scene must hold the same part slots)."""
        parts = env.config.to_dict()["scene"]["parts"]
        if list(self.config["scene"]["parts"]) != list(parts):
            raise SnapshotError(
                f"snapshot holds parts {self.config['scene']['parts']}, the env {parts}: "
                "make the env with the snapshot's scene"
            )
        if self.fill_qpos.shape != (len(parts), 7) or not 0 <= self.target < len(parts):
            raise SnapshotError("snapshot fill does not match its part slots")
        fill = Fill(
            self.fill_qpos,
            self.fill_in_bin,
            self.fill_clearance,
            self.fill_grasp,
            self.fill_seed,
            0.0,
        )
        env._start_episode(
            fill,
            self.target,
            self.estimate_offset,
            self.estimate_rotation,
            self.tcp_position,
            self.tcp_quaternion,
            self.step,
        )
        if self.mj_state.shape != (mujoco.mj_stateSize(env.model, _STATE),):
            raise SnapshotError("snapshot MuJoCo state does not fit this model")
        mujoco.mj_setState(env.model, env.data, self.mj_state, _STATE)
        mujoco.mj_kinematics(env.model, env.data)
        env.dense_reward = self.dense_reward
        env._last_potential = self.last_potential
        env._observe()

    # -- bytes and files ------------------------------------------------------------------
    _ARRAYS = (
        "fill_qpos",
        "fill_in_bin",
        "fill_clearance",
        "fill_grasp",
        "estimate_offset",
        "estimate_rotation",
        "tcp_position",
        "tcp_quaternion",
        "mj_state",
    )

    def to_bytes(self) -> bytes:
        header = {
            "version": SNAPSHOT_VERSION,
            "config": self.config,
            "fill_seed": self.fill_seed,
            "target": self.target,
            "step": self.step,
            "dense_reward": self.dense_reward,
            "last_potential": self.last_potential,
            "meta": self.meta,
            "extra_arrays": sorted(self.arrays),
        }
        arrays = {name: getattr(self, name) for name in self._ARRAYS}
        arrays.update({f"extra_{k}": v for k, v in self.arrays.items()})
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, blob: bytes) -> Snapshot:
        """A snapshot from untrusted bytes, every field checked (see :mod:`twin.snapshot_check`).

        The npz is read by :func:`twin.npz.read_npz` (sizes checked before anything is
        decompressed, numeric arrays only), then shapes, ranges and the env options are
        checked, so a snapshot that loads is one an env can be built from and drawn.
        """
        try:
            members = read_npz(
                blob, max_member_bytes=MAX_ARRAY_BYTES, max_total_bytes=MAX_SNAPSHOT_BYTES
            )
        except NpzError as exc:
            raise SnapshotError(f"not a twin snapshot: {exc}") from None
        header = parse_header(members.pop("header", None))
        missing = [name for name in cls._ARRAYS if name not in members]
        if missing:
            raise SnapshotError(f"not a twin snapshot: it lacks the arrays {missing}")
        arrays = {name: members.pop(name) for name in cls._ARRAYS}
        extra_names = header["extra_arrays"]
        extra = {}
        for k in extra_names:
            if f"extra_{k}" not in members:
                raise SnapshotError(f"snapshot lists the extra array {k!r} but lacks it")
            extra[k] = members[f"extra_{k}"]
        snapshot = cls(
            config=header["config"],
            fill_seed=header["fill_seed"],
            target=header["target"],
            step=header["step"],
            dense_reward=header["dense_reward"],
            last_potential=header["last_potential"],
            meta=header["meta"],
            arrays=extra,
            **arrays,
        )
        check_snapshot(snapshot)
        return snapshot

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_bytes(self.to_bytes())
        return path

    @classmethod
    def load(cls, path: str | Path) -> Snapshot:
        path = Path(path)
        if not path.is_file():
            raise SnapshotError(f"snapshot file not found: {path}")
        return cls.from_bytes(path.read_bytes())
