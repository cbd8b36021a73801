"""Policy versions on disk: what the trainer service publishes and the studio loads and runs.

A `PolicyRegistry(root)` keeps one folder per version, data only (nothing that unpickles)::

    <root>/<version>/policy.safetensors  the SB3 policy's tensors (see trainer.policy_model)
    <root>/<version>/policy.json         policy class + observation / action spaces
    <root>/<version>/config.yaml         the method config it trained with (network, env)
    <root>/<version>/metrics.json        training curve (see trainer.callbacks.TrainingMetrics)
    <root>/<version>/meta.json           version, method, created_at, source, metrics, sha256
    <root>/active.json                   {"version": ...}: the active policy, survives restarts

Versions are `v<seq:04d>-<method>-<sha8>`: sortable (the sequence number grows with every
version the registry adds), unique (the hash is the weights'), readable ("v0003-ref-1a2b3c4d").
Versions made elsewhere (by the trainer service, arriving over Zenoh) keep their name.

`load(version=None)` rebuilds the network from `config.yaml` and `policy.json` and loads the
tensors into it (`trainer.policy_model.rebuild`): a `LoadedPolicy` whose `act(obs)` is the
deterministic action, with the env id and kwargs it trained with (`make_env()` builds it).

Adding is atomic (files are written to a hidden temp folder, then renamed) and idempotent: the
same weights under the same version are accepted again without change, other weights under an
existing version are refused. `add_run` takes a local run directory (`policy.safetensors`, or
the user's own SB3 `policy.zip`, converted), `add_model` an SB3 model in this process.

`bundle(version, signing_key)` / `add_bundle(data, public_key)` are the wire form
(`trainer.policy_bundle`): the five files in one zip, Ed25519-signed by the trainer service;
`add_bundle` refuses a bundle that is unsigned, signed by another key, changed, oversized or
carries code, before it parses anything.

Versions written before this format hold an SB3 `policy.zip` (pickled code): they are listed,
but `load` / `activate` / `bundle` refuse them with `PolicyLegacyError`, whose message names
`avstudio policies convert`, which rewrites them once (`trainer.policy_convert`).

Every problem raises a `PolicyError` subclass whose message says what to do (see
`trainer.policy_errors`).
"""

from __future__ import annotations

import builtins  # `PolicyRegistry.list` shadows `list` in the class body's annotations
import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from demos_store.atomic import SHARED, write_atomic, write_folder
from trainer import policy_bundle
from trainer.policy_errors import (
    CONVERT_COMMAND,
    PolicyBundleError,
    PolicyConflictError,
    PolicyDamagedError,
    PolicyError,
    PolicyLegacyError,
    PolicyNotFoundError,
    PolicySignatureError,
)
from trainer.policy_info import (
    VERSION_RE,
    PolicyInfo,
    check_version,
    seq_of,
    slug,
    sort_key,
    summarize_metrics,
)

# trainer.policy_model (torch, SB3) is imported where a network is built, not here: the studio
# imports this module for its error types and lists without paying for torch.
FILES = policy_bundle.FILES
WEIGHTS, SPEC, LEGACY = "policy.safetensors", "policy.json", "policy.zip"
__all__ = [
    "PolicyBundleError",
    "PolicyConflictError",
    "PolicyDamagedError",
    "PolicyError",
    "PolicyInfo",
    "PolicyLegacyError",
    "PolicyNotFoundError",
    "PolicyRegistry",
    "PolicySignatureError",
]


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
            write_atomic(self.root / "active.json", json.dumps({"version": version}), mode=SHARED)
        return self.get(version)

    def is_legacy(self, version: str) -> bool:
        """Whether a version still holds the old SB3 `policy.zip` instead of safetensors."""
        folder = self._dir(version)
        return (folder / LEGACY).is_file() and not (folder / WEIGHTS).is_file()

    def verify(self, version: str) -> dict[str, Any]:
        """Check a version's files against its meta.json; returns the meta."""
        meta = self._meta(version)
        folder = self._dir(version)
        if self.is_legacy(version):
            raise PolicyLegacyError(
                f"policy {version} is stored as an SB3 policy.zip (pickled code), which is "
                f"not loaded any more: convert it once with `{CONVERT_COMMAND}`"
            )
        for name in FILES:
            if not (folder / name).is_file():
                raise PolicyDamagedError(f"policy {version}: {name} is missing")
        digest = hashlib.sha256((folder / WEIGHTS).read_bytes()).hexdigest()
        if digest != meta.get("sha256"):
            raise PolicyDamagedError(
                f"policy {version}: {WEIGHTS} does not match its sha256 (damaged or replaced); "
                "re-add it from its run directory or the trainer service"
            )
        return meta

    def load(self, version: str | None = None, device: str = "cpu") -> Any:
        """Load a version (default: the active one) for inference: a `LoadedPolicy`."""
        from trainer.config import ConfigError, load_config
        from trainer.policy_model import LoadedPolicy, rebuild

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
            spec = (folder / SPEC).read_text()
            model = rebuild((folder / WEIGHTS).read_bytes(), json.loads(spec), config, device)
        except (OSError, ValueError) as exc:
            raise PolicyDamagedError(f"policy {version}: {exc}") from None
        return LoadedPolicy(self._info(meta, self._active_version()), model, config, folder)

    def path(self, version: str) -> Path:
        """The folder of a version."""
        self._meta(version)
        return self._dir(version)

    # -- adding -------------------------------------------------------------------------------
    def next_version(self, method: str, sha256: str) -> str:
        seq = max((seq_of(v) for v in self.versions()), default=0) + 1
        return f"v{seq:04d}-{slug(method)}-{sha256[:8]}"

    def add_run(
        self, run_dir: str | Path, version: str | None = None, meta: dict[str, Any] | None = None
    ) -> PolicyInfo:
        """Add the result of `trainer.train.train`: its `policy.safetensors` + `policy.json`
        (or, from a run made before them, its `policy.zip`: the user's own file), config and
        metrics."""
        from trainer.policy_model import from_sb3_zip

        run = Path(run_dir)
        spec: dict[str, Any] | str
        try:
            if (run / WEIGHTS).is_file():
                weights, spec = (run / WEIGHTS).read_bytes(), (run / SPEC).read_text()
            else:
                weights, spec = (
                    from_sb3_zip(run / LEGACY) if (run / LEGACY).is_file() else (b"", "")
                )
            config = (run / "config.yaml").read_text()
            metrics = json.loads((run / "metrics.json").read_text())
        except (OSError, ValueError) as exc:
            raise PolicyError(f"{run} is not a finished training run: {exc}") from None
        if not weights:
            raise PolicyError(f"{run} is not a finished training run: it has no {WEIGHTS}")
        source = {"run_dir": str(run), **((meta or {}).get("source") or {})}
        return self.add_files(
            weights, spec, config, metrics, {**(meta or {}), "source": source}, version
        )

    def add_model(
        self,
        model: Any,
        config: str,
        metrics: dict[str, Any] | str,
        meta: dict[str, Any] | None = None,
        version: str | None = None,
    ) -> PolicyInfo:
        """Add an SB3 model (or policy) living in this process, with its config YAML text."""
        from trainer.policy_model import policy_files

        weights, spec = policy_files(model)
        return self.add_files(weights, spec, config, metrics, meta, version)

    def add_files(
        self,
        weights: bytes,
        spec: dict[str, Any] | str,
        config: str,
        metrics: dict[str, Any] | str,
        meta: dict[str, Any] | None = None,
        version: str | None = None,
    ) -> PolicyInfo:
        """Add a version from its pieces (safetensors bytes, policy.json, config YAML, metrics).

        `meta` may carry `method`, `source` (e.g. `{"job": id}`), `created_at` and anything
        else to keep; `version` keeps a name given elsewhere, else the next one is made.
        """
        from trainer.config import ConfigError, validate_config

        if not isinstance(weights, bytes | bytearray) or not _looks_like_safetensors(weights):
            raise PolicyDamagedError(f"policy weights are not {WEIGHTS} (safetensors)")
        try:
            spec_text = spec if isinstance(spec, str) else json.dumps(spec)
            _check_spec(spec_text)
            metrics = json.loads(metrics) if isinstance(metrics, str) else dict(metrics)
            parsed = validate_config(yaml.safe_load(config), source="config.yaml")
        except (ValueError, TypeError, yaml.YAMLError, ConfigError) as exc:
            raise PolicyDamagedError(f"policy spec, config or metrics are invalid: {exc}") from None
        meta = dict(meta or {})
        sha = hashlib.sha256(weights).hexdigest()
        method = str(meta.get("method") or parsed.method)
        with self._locked():
            if version is None:
                existing = [i for i in self.list() if i.sha256 == sha]
                if existing:
                    return existing[-1]
                version = self.next_version(method, sha)
            check_version(version)
            if (self._dir(version) / "meta.json").exists():
                if self._meta(version).get("sha256") != sha:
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
            files = {
                WEIGHTS: bytes(weights),
                SPEC: spec_text.encode(),
                "config.yaml": config.encode(),
                "metrics.json": json.dumps(metrics).encode(),
                "meta.json": json.dumps(full, indent=1).encode(),
            }
            self._write_version(version, files)
        return self.get(version)

    def _write_version(self, version: str, files: dict[str, bytes]) -> None:
        """Write a version's folder atomically and durably (`demos_store.atomic`)."""
        write_folder(self._dir(version), files, mode=SHARED)

    def rewrite(self, version: str, files: dict[str, bytes]) -> PolicyInfo:
        """Replace an existing version's files at once, keeping its name (for conversions)."""
        folder = self.path(version)
        with self._locked():
            old = folder.with_name(f".old-{version}-{time.monotonic_ns()}")
            os.rename(folder, old)
            try:
                self._write_version(version, files)
            except BaseException:
                os.rename(old, folder)
                raise
            shutil.rmtree(old, ignore_errors=True)
        return self.get(version)

    def legacy_versions(self) -> builtins.list[str]:
        """Versions still stored as SB3 `policy.zip` (see `trainer.policy_convert`)."""
        return [v for v in self.versions() if self.is_legacy(v)]

    # -- one signed blob for the wire ---------------------------------------------------------
    def bundle(self, version: str, signing_key: bytes) -> bytes:
        """A version's five files as one bundle, signed with the raw Ed25519 `signing_key`."""
        self.verify(version)
        folder = self._dir(version)
        return policy_bundle.pack({n: (folder / n).read_bytes() for n in FILES}, signing_key)

    def add_bundle(self, data: bytes, public_key: bytes) -> PolicyInfo:
        """Add a version received as a bundle, under the version its meta.json names, if its
        signature verifies under `public_key` (`PolicySignatureError`, `PolicyBundleError`)."""
        return self.add_files(**policy_bundle.read_version(data, public_key))


def _looks_like_safetensors(data: bytes) -> bool:
    """A safetensors header: 8 bytes little-endian length, then a JSON object."""
    if len(data) < 10:
        return False
    size = int.from_bytes(data[:8], "little")
    return 2 <= size <= len(data) - 8 and data[8:9] == b"{"


def _check_spec(text: str) -> None:
    spec = json.loads(text)
    if not isinstance(spec, dict) or spec.get("kind") != "avstudio-policy-spec":
        raise ValueError(f"{SPEC} is not an avstudio-policy-spec")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
