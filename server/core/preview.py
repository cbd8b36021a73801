"""Policy preview: where the active policy would move the TCP from the current state.

`proposed_tcp_pose(env, action)` applies `twin.env.BinPickingEnv.step`'s action scaling to the
TCP pose without stepping the env: single-axis selection (the paper's mode), each component
clipped to [-1, 1] and scaled by ``max_translation`` / ``max_rotation``, the translation's
length capped at ``max_translation``, the position clamped to the bin's inner footprint and
z ∈ [-0.02, 0.35] m, and a rotation refused when it would tilt the approach axis more than
75° from straight down. So the ghost is exactly the pose the next `step(action)` reaches.

`PolicyPreview` runs the policy off the control thread: `request(session)` (called from a
session listener, i.e. on the control thread) only copies the observation and the TCP pose
(a few microseconds) and wakes the preview's own thread, which loads the active policy once
per version (`PolicyRegistry.load`: tensors into a rebuilt network, nothing unpickled),
computes `act(obs)` and the proposed pose and hands it to `on_pose(position, wxyz, version)`;
requests that pile up meanwhile collapse to the newest.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from twin.rotations import quat_axes, quat_mul, rotvec_quat

log = logging.getLogger("avstudio.preview")
PoseCallback = Callable[[np.ndarray | None, np.ndarray | None, str | None], None]


def _unit(v: float) -> float:
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


def tcp_state(env) -> tuple[list[float], list[float]]:
    """The TCP's position and quaternion (wxyz) as the env steps them (copies)."""
    return list(env.replay_state()[:3]), list(env.replay_state()[3:7])


def step_pose(env, position, wxyz, action) -> tuple[np.ndarray, np.ndarray]:
    """The TCP pose (position, wxyz) after ``env.step(action)`` from (position, wxyz)."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"a preview needs a finite action of shape (6,), got {a.shape}")
    if env.config.action_mode == "single_axis":
        k = int(np.argmax(np.abs(a)))
        a = np.where(np.arange(6) == k, a, 0.0)
    mt, mr = env.config.max_translation, env.config.max_rotation
    d = np.array([_unit(v) * mt for v in a[:3]])
    length = float(np.linalg.norm(d))
    if length > mt:
        d *= mt / length
    hx, hy = env.config.scene.carrier.half_inner
    p = np.asarray(position, dtype=float) + d
    p = np.array([min(max(p[0], -hx), hx), min(max(p[1], -hy), hy), min(max(p[2], -0.02), 0.35)])
    q = list(map(float, wxyz))
    rx, ry, rz = (float(v) for v in a[3:])
    if rx or ry or rz:
        turned = quat_mul(rotvec_quat(_unit(rx) * mr, _unit(ry) * mr, _unit(rz) * mr), q)
        if -quat_axes(turned)[2][2] >= math.cos(math.radians(75.0)):
            q = turned
    return p, np.asarray(q)


def proposed_tcp_pose(env, action) -> tuple[np.ndarray, np.ndarray]:
    """The pose (position, wxyz) ``env.step(action)`` would move the TCP to, env untouched."""
    position, wxyz = tcp_state(env)
    return step_pose(env, position, wxyz, action)


class PolicyCache:
    """The active policy of a registry, loaded once per version and shared (thread-safe)."""

    def __init__(self, registry) -> None:
        self.registry = registry
        self._lock = threading.Lock()
        self._loaded: Any = None
        self._failed: str | None = None

    def get(self):
        """The `LoadedPolicy` of the active version, or None (no active policy)."""
        if self.registry is None:
            return None
        active = self.registry.active()
        if active is None:
            return None
        with self._lock:
            if self._loaded is None or self._loaded.version != active.version:
                if self._failed == active.version:
                    return None
                try:
                    self._loaded = self.registry.load(active.version)
                    self._failed = None
                except ValueError as exc:  # a PolicyError: legacy zip, damaged files ...
                    log.warning("preview: cannot load policy %s: %s", active.version, exc)
                    self._failed, self._loaded = active.version, None
                    return None
                except Exception:
                    log.exception("preview: cannot load policy %s", active.version)
                    self._failed, self._loaded = active.version, None
                    return None
            return self._loaded


class PolicyPreview:
    """Latest-only policy preview of one session, on its own thread (see the module doc)."""

    def __init__(self, cache: PolicyCache, env, on_pose: PoseCallback) -> None:
        self.cache, self.env, self.on_pose = cache, env, on_pose
        self.enabled = True
        self.last_act_ms: float | None = None
        self._cv = threading.Condition()
        self._pending: tuple[np.ndarray, list[float], list[float]] | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="policy-preview")
        self._thread.start()

    def request(self, observation, position, wxyz) -> None:
        """Ask for a preview from this state (cheap: copies and a notify)."""
        if not self.enabled:
            return
        with self._cv:
            self._pending = (np.array(observation, dtype=np.float32), list(position), list(wxyz))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                obs, position, wxyz = self._pending
                self._pending = None
            try:
                self._preview(obs, position, wxyz)
            except Exception:
                log.exception("policy preview failed")
                with contextlib.suppress(Exception):
                    self.on_pose(None, None, None)

    def _preview(self, obs, position, wxyz) -> None:
        policy = self.cache.get()
        if policy is None or not self.enabled:
            self.on_pose(None, None, None)
            return
        t0 = time.perf_counter()
        action = policy.act(obs)
        self.last_act_ms = (time.perf_counter() - t0) * 1e3
        p, q = step_pose(self.env, position, wxyz, action)
        self.on_pose(p, q, policy.version)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
