"""Policy versions on disk: what the trainer service publishes and the studio loads and runs.

A `PolicyRegistry(root)` keeps one folder per version::

    <root>/<version>/policy.zip     SB3 model (HybridPPO / HybridSAC)
    <root>/<version>/config.yaml    the method config it trained with (env id and kwargs)
    <root>/<version>/metrics.json   training curve (see trainer.callbacks.TrainingMetrics)
    <root>/<version>/meta.json      version, method, created_at, source, metrics summary, sha256
    <root>/active.json              {"version": ...}: the active policy, survives restarts

Versions are `v<seq:04d>-<method>-<sha8>`: sortable (the sequence number grows with every
version the registry adds), unique (the hash is the weights'), readable ("v0003-ref-1a2b3c4d").
Versions made elsewhere (by the trainer service, arriving over Zenoh) keep their name.

Adding is atomic (files are written to a hidden temp folder, then renamed) and idempotent: the
same weights under the same version are accepted again without change, other weights under an
existing version are refused. Every problem raises a `PolicyError` subclass whose message says
what to do: `PolicyNotFoundError`, `PolicyDamagedError`, `PolicyConflictError`.

`bundle(version)` / `add_bundle(data)` turn a version into one blob and back (a zip of the four
files): the form it takes on the bus.

`load(version=None)` returns a `LoadedPolicy` (default: the active version) whose `act(obs)` is
the deterministic action, with the env id and kwargs it trained with (`make_env()` builds it).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import math
import os
import re
import shutil
import tempfile
import time
import zipfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

FILES = ("policy.zip", "config.yaml", "metrics.json", "meta.json")
VERSION_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_SEQ_RE = re.compile(r"^v(\d+)-")
MAX_BUNDLE_BYTES = 512 * 1024 * 1024


class PolicyError(ValueError):
    """Base of every registry problem; the message says what to do."""


class PolicyNotFoundError(PolicyError, KeyError):
    """No such version (or no active version)."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else "policy not found"


class PolicyDamagedError(PolicyError):
    """A version's files are missing, unreadable, or not what its meta.json says."""


class PolicyConflictError(PolicyError):
    """A version name already holds other weights."""


@dataclass(frozen=True)
class PolicyInfo:
    """One version as listed: what `meta.json` holds, plus whether it is active."""

    version: str
    method: str
    created_at: str
    sha256: str
    metrics: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    env_id: str | None = None
    active: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def seq_of(version: str) -> int:
    """The sequence number of a `v<seq>-...` version, else -1 (sorts first)."""
    match = _SEQ_RE.match(version)
    return int(match.group(1)) if match else -1


def sort_key(version: str) -> tuple[int, str]:
    return seq_of(version), version


def check_version(version: str) -> str:
    if not isinstance(version, str) or not VERSION_RE.match(version):
        raise PolicyError(
            f"invalid policy version {version!r}: use letters, digits, '.', '_' and '-' "
            "(at most 128 characters, not starting with a dot or dash)"
        )
    return version


def _slug(method: str) -> str:
    slug = re.sub(r"[^a-z0-9_]+", "_", str(method).lower()).strip("_")
    return slug[:32] or "policy"


def _finite(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def summarize_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The few numbers a list of policies shows: final success / reward / length, steps."""
    from trainer.evaluate import final_value

    summary: dict[str, Any] = {"num_timesteps": int(metrics.get("num_timesteps") or 0)}
    for key, name in (
        ("success_rate", "final_success"),
        ("reward_mean", "final_reward"),
        ("length_mean", "final_length"),
    ):
        try:
            summary[name] = _finite(final_value(metrics, key))
        except (KeyError, TypeError, ValueError):
            summary[name] = None
    for key in ("wall_time_s", "fps"):
        if key in metrics:
            summary[key] = _finite(metrics[key])
    return summary


class LoadedPolicy:
    """A version ready to act: `act(obs)` is the policy's deterministic (mean) action."""

    def __init__(self, info: PolicyInfo, model: Any, config: Any, path: Path) -> None:
        self.info, self.model, self.config, self.path = info, model, config, path
        self.version = info.version
        self.env_id: str = config.env.id
        self.env_kwargs: dict[str, Any] = dict(config.env.kwargs)
        self.observation_shape = tuple(model.observation_space.shape or ())
        self.action_space = model.action_space

    def act(self, obs: Any) -> np.ndarray:
        """The action for one observation (or a batch of them), in the env's action space."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != self.observation_shape and obs.shape[1:] != self.observation_shape:
            raise PolicyError(
                f"policy {self.version} observes shape {self.observation_shape}, got {obs.shape}"
            )
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def make_env(self, dense_reward: bool = False) -> Any:
        """The env this policy trained in (its config's id and kwargs), shaping off by default."""
        import gymnasium

        from trainer.train import make_env

        try:
            env = make_env(self.env_id, dict(self.env_kwargs))
        except gymnasium.error.Error as exc:  # e.g. trained in a twin version no longer here
            raise PolicyError(
                f"policy {self.version} acts in {self.env_id}, which cannot be made here "
                f"({exc}): train a new version"
            ) from None
        if hasattr(env.unwrapped, "set_dense_reward"):
            env.unwrapped.set_dense_reward(dense_reward)
        return env


class PolicyRegistry:
    """Policy versions under `root`; safe to share between processes (a file lock orders adds)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    # -- locking ------------------------------------------------------------------------------
    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        with open(self.root / ".lock", "a+") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    # -- reading ------------------------------------------------------------------------------
    def _dir(self, version: str) -> Path:
        return self.root / check_version(version)

    def versions(self) -> list[str]:
        """Every complete version, oldest first."""
        found = [
            p.name
            for p in self.root.iterdir()
            if p.is_dir() and VERSION_RE.match(p.name) and (p / "meta.json").exists()
        ]
        return sorted(found, key=sort_key)

    def _meta(self, version: str) -> dict[str, Any]:
        folder = self._dir(version)
        if not folder.is_dir():
            known = ", ".join(self.versions()[-5:]) or "none yet"
            raise PolicyNotFoundError(f"unknown policy version {version!r} (newest: {known})")
        try:
            meta = json.loads((folder / "meta.json").read_text())
        except (OSError, ValueError) as exc:
            raise PolicyDamagedError(f"policy {version}: meta.json is unreadable ({exc})") from None
        if not isinstance(meta, dict) or meta.get("version") != version:
            raise PolicyDamagedError(f"policy {version}: meta.json does not describe {version}")
        return meta

    def _info(self, meta: dict[str, Any], active: str | None) -> PolicyInfo:
        return PolicyInfo(
            version=meta["version"],
            method=str(meta.get("method", "")),
            created_at=str(meta.get("created_at", "")),
            sha256=str(meta.get("sha256", "")),
            metrics=dict(meta.get("metrics") or {}),
            source=dict(meta.get("source") or {}),
            env_id=meta.get("env_id"),
            active=meta["version"] == active,
        )

    def get(self, version: str) -> PolicyInfo:
        """One version's info; `PolicyNotFoundError` if there is none of that name."""
        return self._info(self._meta(version), self._active_version())

    def list(self) -> list[PolicyInfo]:
        """Every version, oldest first (damaged ones are left out: `get` says what is wrong)."""
        active = self._active_version()
        out = []
        for version in self.versions():
            try:
                out.append(self._info(self._meta(version), active))
            except PolicyError:
                continue
        return out

    def latest(self) -> PolicyInfo | None:
        listed = self.list()
        return listed[-1] if listed else None

    def _active_version(self) -> str | None:
        try:
            data = json.loads((self.root / "active.json").read_text())
        except (OSError, ValueError):
            return None
        version = data.get("version") if isinstance(data, dict) else None
        return version if isinstance(version, str) and VERSION_RE.match(version) else None

    def active(self) -> PolicyInfo | None:
        """The active version, or None when none was activated (or it was removed)."""
        version = self._active_version()
        if version is None:
            return None
        try:
            return self.get(version)
        except PolicyError:
            return None

    def activate(self, version: str) -> PolicyInfo:
        """Make `version` the active one (persisted in `active.json`)."""
        self.verify(version)
        with self._locked():
            _write_atomic(self.root / "active.json", json.dumps({"version": version}).encode())
        return self.get(version)

    def verify(self, version: str) -> dict[str, Any]:
        """Check a version's files against its meta.json; returns the meta."""
        meta = self._meta(version)
        folder = self._dir(version)
        for name in FILES:
            if not (folder / name).is_file():
                raise PolicyDamagedError(f"policy {version}: {name} is missing")
        digest = hashlib.sha256((folder / "policy.zip").read_bytes()).hexdigest()
        if digest != meta.get("sha256"):
            raise PolicyDamagedError(
                f"policy {version}: policy.zip does not match its sha256 (damaged or replaced); "
                "re-add it from its run directory or the trainer service"
            )
        return meta

    def load(self, version: str | None = None, device: str = "cpu") -> LoadedPolicy:
        """Load a version (default: the active one) for inference."""
        from trainer.config import ConfigError, load_config
        from trainer.train import ensure_registered, load_model

        if version is None:
            version = self._active_version()
            if version is None:
                raise PolicyNotFoundError("no active policy: activate a version first")
        meta = self.verify(version)
        folder = self._dir(version)
        try:
            config = load_config(folder / "config.yaml")
        except ConfigError as exc:
            raise PolicyDamagedError(f"policy {version}: config.yaml is invalid: {exc}") from None
        try:
            ensure_registered(config.env.id)
            model = load_model(folder / "policy.zip", device=device)
        except Exception as exc:  # SB3 raises many kinds on a bad zip
            raise PolicyDamagedError(f"policy {version}: cannot load policy.zip: {exc}") from None
        return LoadedPolicy(self._info(meta, self._active_version()), model, config, folder)

    def path(self, version: str) -> Path:
        """The folder of a version (its `policy.zip` is what `load_model` reads)."""
        self._meta(version)
        return self._dir(version)

    # -- adding -------------------------------------------------------------------------------
    def next_version(self, method: str, sha256: str) -> str:
        seq = max((seq_of(v) for v in self.versions()), default=0) + 1
        return f"v{seq:04d}-{_slug(method)}-{sha256[:8]}"

    def add_run(
        self, run_dir: str | Path, version: str | None = None, meta: dict[str, Any] | None = None
    ) -> PolicyInfo:
        """Add the result of `trainer.train.train` (its `policy.zip`, config, metrics)."""
        run = Path(run_dir)
        try:
            policy = (run / "policy.zip").read_bytes()
            config = (run / "config.yaml").read_text()
            metrics = json.loads((run / "metrics.json").read_text())
        except (OSError, ValueError) as exc:
            raise PolicyError(f"{run} is not a finished training run: {exc}") from None
        source = {"run_dir": str(run), **((meta or {}).get("source") or {})}
        return self.add_bytes(policy, config, metrics, {**(meta or {}), "source": source}, version)

    def add_bytes(
        self,
        policy: bytes,
        config: str,
        metrics: dict[str, Any] | str,
        meta: dict[str, Any] | None = None,
        version: str | None = None,
    ) -> PolicyInfo:
        """Add a version from its pieces (weights zip, config YAML text, metrics).

        `meta` may carry `method`, `source` (e.g. `{"job": id}`), `created_at` and anything
        else to keep; `version` keeps a name given elsewhere, else the next one is made.
        """
        from trainer.config import ConfigError, validate_config

        if not isinstance(policy, bytes | bytearray) or not zipfile.is_zipfile(io.BytesIO(policy)):
            raise PolicyDamagedError("policy weights are not a zip file (an SB3 policy.zip)")
        try:
            metrics = json.loads(metrics) if isinstance(metrics, str) else dict(metrics)
            parsed = validate_config(yaml.safe_load(config), source="config.yaml")
        except (ValueError, TypeError, yaml.YAMLError, ConfigError) as exc:
            raise PolicyDamagedError(f"policy config or metrics are invalid: {exc}") from None
        meta = dict(meta or {})
        sha = hashlib.sha256(policy).hexdigest()
        method = str(meta.get("method") or parsed.method)
        with self._locked():
            if version is None:
                existing = [i for i in self.list() if i.sha256 == sha]
                if existing:
                    return existing[-1]
                version = self.next_version(method, sha)
            check_version(version)
            if (self._dir(version) / "meta.json").exists():
                old = self._meta(version)
                if old.get("sha256") != sha:
                    raise PolicyConflictError(
                        f"policy version {version} already exists with other weights"
                    )
                return self.get(version)
            full = {
                **meta,
                "version": version,
                "method": method,
                "trainer_type": parsed.trainer_type,
                "env_id": parsed.env.id,
                "created_at": meta.get("created_at") or _now(),
                "source": dict(meta.get("source") or {}),
                "metrics": meta.get("metrics") or summarize_metrics(metrics),
                "sha256": sha,
            }
            tmp = Path(tempfile.mkdtemp(prefix=".add-", dir=self.root))
            try:
                (tmp / "policy.zip").write_bytes(bytes(policy))
                (tmp / "config.yaml").write_text(config)
                (tmp / "metrics.json").write_text(json.dumps(metrics))
                (tmp / "meta.json").write_text(json.dumps(full, indent=1))
                for name in FILES:
                    _fsync(tmp / name)
                os.rename(tmp, self._dir(version))
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        return self.get(version)

    # -- one blob for the wire ------------------------------------------------------------------
    def bundle(self, version: str) -> bytes:
        """A version's four files as one zip blob (what `add_bundle` takes)."""
        self.verify(version)
        folder = self._dir(version)
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as archive:
            for name in FILES:
                archive.write(folder / name, name)
        return out.getvalue()

    def add_bundle(self, data: bytes) -> PolicyInfo:
        """Add a version received as a `bundle` blob, under the version its meta.json names."""
        return self.add_bytes(**unpack_bundle(data))


def unpack_bundle(data: bytes) -> dict[str, Any]:
    """The pieces of a bundle as `add_bytes` keyword arguments; `PolicyDamagedError` if bad."""
    if not isinstance(data, bytes | bytearray) or len(data) > MAX_BUNDLE_BYTES:
        raise PolicyDamagedError("a policy bundle must be bytes of at most 512 MiB")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            names = set(archive.namelist())
            if not set(FILES) <= names:
                raise PolicyDamagedError(f"policy bundle lacks {sorted(set(FILES) - names)}")
            meta = json.loads(archive.read("meta.json"))
            pieces = {
                "policy": archive.read("policy.zip"),
                "config": archive.read("config.yaml").decode(),
                "metrics": json.loads(archive.read("metrics.json")),
            }
    except (zipfile.BadZipFile, ValueError, UnicodeDecodeError, KeyError) as exc:
        raise PolicyDamagedError(f"not a policy bundle: {exc}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("version"), str):
        raise PolicyDamagedError("policy bundle: meta.json names no version")
    if hashlib.sha256(pieces["policy"]).hexdigest() != meta.get("sha256"):
        raise PolicyDamagedError("policy bundle: weights do not match their sha256")
    return {**pieces, "meta": meta, "version": check_version(meta["version"])}


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _fsync(path: Path) -> None:
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    tmp.replace(path)
