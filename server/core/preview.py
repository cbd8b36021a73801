"""Policy preview: where the active policy would move the TCP from the current state.

`proposed_tcp_pose(env, action)` is `twin.kinematics.apply_action` from the env's TCP pose,
the very function `env.step` moves the TCP with, without stepping the env: so the ghost is
exactly the pose the next `step(action)` reaches.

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
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from twin.kinematics import apply_action

log = logging.getLogger("avstudio.preview")
PoseCallback = Callable[[np.ndarray | None, np.ndarray | None, str | None], None]


def tcp_state(env) -> tuple[list[float], list[float]]:
    """The TCP's position and quaternion (wxyz) as the env steps them (copies)."""
    return list(env.replay_state()[:3]), list(env.replay_state()[3:7])


def step_pose(env, position, wxyz, action) -> tuple[np.ndarray, np.ndarray]:
    """The TCP pose (position, wxyz) after ``env.step(action)`` from (position, wxyz)."""
    move = apply_action(env.unwrapped.action_limits, position, wxyz, np.asarray(action).reshape(-1))
    return np.asarray(move.position), np.asarray(move.wxyz)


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
                pending, self._pending = self._pending, None
                if self._closed or pending is None:  # None only when closed
                    return
            obs, position, wxyz = pending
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
