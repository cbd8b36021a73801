"""Random bin fills made by physics, and a seeded pool of them.

A fill drops every part slot of the scene from a random pose above the bin, simulates until
the parts rest, and parks the parts that bounced out. Settling costs ~0.1-0.3 s, so episodes
draw from a :class:`FillPool`: fill ``i`` of a pool is a pure function of (scene, pool seed,
``i``), made on first use and kept in memory and, optionally, in a cache directory shared by
processes (vectorized envs).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import mujoco
import numpy as np

from twin.rotations import mat_to_quat, random_rotation
from twin.scene import Scene

FILL_FORMAT = 7  # files hold the Fill's fields by name (5 lacked two: never read back)


@dataclass(frozen=True)
class Fill:
    """Resting poses of all part slots (qpos rows: x, y, z, qw, qx, qy, qz) and which are in use."""

    qpos: np.ndarray  # (n_parts, 7)
    in_bin: np.ndarray  # (n_parts,) bool
    clearance: np.ndarray  # (n_parts,) m kept by the part's best collision-free grasp, 0: none
    grasp: np.ndarray  # (n_parts, 7) that grasp's TCP pose in the part frame (pos, quat)
    seed: int
    settle_time: float  # simulated seconds until rest

    @property
    def graspable(self) -> np.ndarray:
        """Parts with a collision-free grasp (see :mod:`twin.grasping`)."""
        return self.clearance > 0

    def apply(self, scene: Scene, data: mujoco.MjData) -> None:
        """Write the part poses into ``data`` (velocities zeroed)."""
        for i, adr in enumerate(scene.part_qpos):
            data.qpos[adr : adr + 7] = self.qpos[i]
            dof = scene.part_dof[i]
            data.qvel[dof : dof + 6] = 0.0


def settle_fill(
    scene: Scene,
    seed: int,
    *,
    max_time: float = 4.0,
    rest_speed: float = 0.01,
    rest_spin: float = 1.0,
    data: mujoco.MjData | None = None,
) -> Fill:
    """Drop all parts from random poses and simulate until they rest (or ``max_time``)."""
    from twin.grasping import plan_fill_grasps

    rng = np.random.default_rng(seed)
    m = scene.model
    d = data if data is not None else mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    scene.set_mode("fill")
    try:
        scene.place_gripper(d, np.array([0.0, 0.0, 3.0]), np.array([0.0, 1.0, 0.0, 0.0]))
        hx, hy = scene.config.carrier.half_inner
        height = scene.config.carrier.inner_height
        order = rng.permutation(scene.n_parts)
        z = 0.04
        for slot in order:
            spec = scene.specs[slot]
            r = spec.bounding_radius
            adr = scene.part_qpos[slot]
            margin_x, margin_y = max(hx - 0.6 * r, 0.01), max(hy - 0.6 * r, 0.01)
            pos = [rng.uniform(-margin_x, margin_x), rng.uniform(-margin_y, margin_y), z + r]
            d.qpos[adr : adr + 3] = pos
            d.qpos[adr + 3 : adr + 7] = mat_to_quat(random_rotation(rng))
            z += 0.9 * r * rng.uniform(0.5, 1.0)
        check_every = 25
        steps = int(max_time / m.opt.timestep)
        lin = np.concatenate([np.arange(a, a + 3) for a in scene.part_dof])
        ang = lin + 3
        settled_at = max_time
        for k in range(1, steps + 1):
            mujoco.mj_step(m, d)
            if (
                k % check_every == 0
                and k * m.opt.timestep > 0.5
                and np.abs(d.qvel[lin]).max() < rest_speed
                and np.abs(d.qvel[ang]).max() < rest_spin
            ):
                settled_at = k * m.opt.timestep
                break
        qpos = np.array([d.qpos[a : a + 7] for a in scene.part_qpos])
        in_bin = (
            (np.abs(qpos[:, 0]) < hx)
            & (np.abs(qpos[:, 1]) < hy)
            & (qpos[:, 2] > -0.005)
            & (qpos[:, 2] < height)
        )
        for slot in np.flatnonzero(~in_bin):
            qpos[slot] = np.concatenate([scene.park_position(int(slot)), [1.0, 0.0, 0.0, 0.0]])
        qpos[:, 3:] /= np.linalg.norm(qpos[:, 3:], axis=1, keepdims=True)
    finally:
        scene.set_mode("episode")
    clearance, grasp = plan_fill_grasps(scene, qpos, in_bin)
    return Fill(qpos, in_bin, clearance, grasp, int(seed), float(settled_at))


class FillPool:
    """A deterministic, lazily made set of ``size`` fills for one scene."""

    def __init__(
        self, scene: Scene, size: int = 64, seed: int = 0, cache_dir: str | Path | None = None
    ) -> None:
        if size < 1:
            raise ValueError(f"fill pool size must be >= 1, not {size}")
        self.scene, self.size, self.seed = scene, int(size), int(seed)
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._fills: dict[int, Fill] = {}
        self._data = mujoco.MjData(scene.model)
        key = f"{FILL_FORMAT}|{scene.config.key()}|{self.seed}"
        self._key = hashlib.sha1(key.encode()).hexdigest()[:20]

    def fill_seed(self, index: int) -> int:
        return int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0])

    def get(self, index: int) -> Fill:
        if not 0 <= index < self.size:
            raise IndexError(f"fill index {index} outside pool of {self.size}")
        fill = self._fills.get(index)
        if fill is None:
            fill = self._load(index)
            if fill is None:
                fill = settle_fill(self.scene, self.fill_seed(index), data=self._data)
                self._store(index, fill)
            self._fills[index] = fill
        return fill

    def _path(self, index: int) -> Path | None:
        return self.cache_dir / f"{self._key}_{index}.npz" if self.cache_dir else None

    def _load(self, index: int) -> Fill | None:
        path = self._path(index)
        if path is None or not path.exists():
            return None
        try:
            with np.load(path) as z:  # the writer's names: the dataclass's own fields
                values = {f.name: z[f.name] for f in fields(Fill)}
            values |= {"seed": int(values["seed"]), "settle_time": float(values["settle_time"])}
            fill = Fill(**values)
        except Exception:  # a torn or foreign cache file is simply remade
            return None
        if fill.qpos.shape != (self.scene.n_parts, 7) or fill.seed != self.fill_seed(index):
            return None
        return fill

    def _store(self, index: int, fill: Fill) -> None:
        """Atomic (temp file + rename) but not fsynced, unlike ``demos_store.atomic``: a cache
        file lost or torn by a power cut is refused by :meth:`_load` and settled again, and
        twin imports nothing of ours."""
        path = self._path(index)
        if path is None:
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **asdict(fill))
            os.replace(tmp, path)
        except OSError:  # the cache is an optimisation: a read-only disk must not stop episodes
            pass


def default_cache_dir() -> Path | None:
    """``$AVSTUDIO_CACHE`` (or ``$XDG_CACHE_HOME/avstudio``, ``~/.cache/avstudio``)/fills.

    Set ``AVSTUDIO_CACHE=off`` to keep fills in memory only.
    """
    root = os.environ.get("AVSTUDIO_CACHE")
    if root == "off":
        return None
    if not root:
        root = os.path.join(
            os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "avstudio"
        )
    return Path(root) / "fills"
