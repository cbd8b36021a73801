"""Stored scenes as twin envs: load a snapshot, build the env it fits, draw a top view.

A scene in the store is a twin ``Snapshot`` blob (from the twin itself, or from the perception
pipeline, which adds the point cloud and pose estimates). :func:`env_for_snapshot` builds an
env with the snapshot's own part slots and options, so restoring it rebuilds exactly that
scene.
"""

from __future__ import annotations

import re
from pathlib import Path, PurePosixPath
from typing import Any

from server.core.errors import Invalid
from twin.env import BinPickingEnv
from twin.env_config import EnvConfig
from twin.klt import KLT_4147, KLT_6429
from twin.parts import BUILTIN_PARTS, resolve_part
from twin.perception.thumbnail import top_view_png as perception_top_view
from twin.scene import SceneConfig
from twin.snapshot import Snapshot

CARRIERS = {KLT_4147.name: KLT_4147, KLT_6429.name: KLT_6429}


MODEL_NAME = re.compile(r"[A-Za-z0-9_\-]{1,64}")
MAX_MODELS = 8  # model fields of one upload
MODEL_SUFFIXES = (".stl", ".obj", ".ply")
UNITS = ("m", "cm", "mm", "in")


def load_snapshot(blob: bytes) -> Snapshot:
    """A stored or uploaded snapshot, checked (``Snapshot.from_bytes``): SnapshotError → 422."""
    return Snapshot.from_bytes(blob)


def check_scene(snapshot: Snapshot) -> None:
    """Refuse a snapshot this studio cannot make a session of (unknown carrier, part, option)."""
    env_config_for(snapshot)


def parse_models(items: list[str], models_dir: Path) -> dict[str, Any]:
    """Upload ``model`` fields ``NAME=builtin``, ``NAME=<built-in part>`` or
    ``NAME=<file>[:unit]``.

    A file is a path relative to ``models_dir`` (``<data-dir>/models``); absolute paths, ``..``
    and symlinks out of it are refused with the same message as a missing file, so the answer
    never tells whether some server path exists. Values: None (built-in by NAME), a built-in
    part name, the resolved file, or (file, unit) for ``:m``, ``:cm``, ``:mm``, ``:in``.
    """
    if len(items) > MAX_MODELS:
        raise Invalid(f"give at most {MAX_MODELS} model fields, got {len(items)}")
    out: dict[str, Any] = {}
    for item in items:
        name, sep, source = (part.strip() for part in item.partition("="))
        if not sep or not source or not MODEL_NAME.fullmatch(name):
            raise Invalid(
                f"model {item[:80]!r} must be NAME=builtin, NAME=<built-in part> or "
                "NAME=<file in the studio's models folder>[:unit]; NAME is 1-64 of A-Z a-z 0-9 _ -"
            )
        if source == "builtin":
            if name not in BUILTIN_PARTS:
                raise Invalid(
                    f"model {name!r}=builtin: no built-in part is called {name!r} "
                    f"(built-in: {', '.join(sorted(BUILTIN_PARTS))})"
                )
            out[name] = None
        elif source in BUILTIN_PARTS:
            out[name] = source
        else:
            path, colon, unit = source.rpartition(":")
            if colon and unit in UNITS:  # NAME=FILE:mm, as on the CLI
                out[name] = (_model_file(name, path, models_dir), unit)
            else:
                out[name] = _model_file(name, source, models_dir)
    return out


def _model_file(name: str, source: str, models_dir: Path) -> Path:
    refusal = Invalid(
        f"model {name!r}: {source[:80]!r} is neither a built-in part "
        f"({', '.join(sorted(BUILTIN_PARTS))}) nor a {'/'.join(MODEL_SUFFIXES)} file in the "
        "studio's models folder (<data-dir>/models/; give the path relative to it)"
    )
    return models_folder_file(source, models_dir, refusal)


def models_folder_file(source: str, models_dir: Path, refusal: Invalid) -> Path:
    """A mesh file inside ``models_dir``, or ``refusal``: absolute paths, ``..``, other
    suffixes and symlinks out of the folder all get the same message, so the answer never
    tells whether some server path exists."""
    rel = PurePosixPath(source)
    if (
        rel.is_absolute()
        or any(c in source for c in ("\\", "\x00", ":"))
        or any(p in ("..", ".") for p in rel.parts)
        or rel.suffix.lower() not in MODEL_SUFFIXES
    ):
        raise refusal
    try:
        root = models_dir.resolve(strict=True)
        real = (root / rel).resolve(strict=True)
    except (OSError, RuntimeError):
        raise refusal from None
    if not real.is_relative_to(root) or not real.is_file():
        raise refusal
    return real


def load_container(item: str, models_dir: Path) -> Any:
    """The upload's ``bin_model`` field, ``FILE[:unit]`` in the models folder: the container
    mesh the estimator crops the scan with (frame: inner floor centre, z up)."""
    from twin.perception.container import ContainerModel

    real, unit = container_file(item, models_dir)
    return ContainerModel.from_file(real, unit)  # PerceptionError (unreadable, wrong size) → 422


def container_file(item: str, models_dir: Path) -> tuple[Path, str]:
    """(file, unit) of a ``bin_model`` field ``FILE[:unit]`` in the models folder."""
    path, colon, unit = item.strip().rpartition(":")
    if not colon or unit not in UNITS:
        path, unit = item.strip(), "m"
    refusal = Invalid(
        f"bin_model {item[:80]!r} must be a {'/'.join(MODEL_SUFFIXES)} file in the studio's "
        "models folder (<data-dir>/models/, the path relative to it), optionally with :m, "
        ":cm, :mm or :in"
    )
    return models_folder_file(path, models_dir, refusal), unit


def load_models(models: dict[str, Any], models_dir: Path) -> dict[str, Any]:
    """PartModels of parsed ``model`` fields; messages name files as ``models/<file>``."""
    from twin.perception.models import get_model

    out = {}
    for name, source in models.items():
        if isinstance(source, Path | tuple):
            path, unit = source if isinstance(source, tuple) else (source, "m")
            label = f"models/{path.relative_to(models_dir.resolve()).as_posix()}"
            out[name] = get_model(path, name, units=unit, label=label)
        else:
            out[name] = get_model(source or name, name)
    return out


def model_labels(models: dict[str, Any], models_dir: Path) -> dict[str, str]:
    """How a scene's meta names its models: "builtin" or ``models/<file>``, never a server path."""
    root = models_dir.resolve()
    out = {}
    for name, model in models.items():
        source = getattr(model, "source", None)
        out[name] = (
            f"models/{Path(source[0]).relative_to(root).as_posix()}" if source else "builtin"
        )
    return out


def env_config_for(snapshot: Snapshot, **overrides: Any) -> EnvConfig:
    cfg = dict(snapshot.config)
    scene = cfg.pop("scene", {}) or {}
    carrier = CARRIERS.get(scene.get("carrier", KLT_4147.name))
    if carrier is None:
        raise Invalid(f"scene uses carrier {scene.get('carrier')!r}, which this studio lacks")
    parts = tuple(scene.get("parts") or ())
    if not parts:
        raise Invalid("scene snapshot names no part slots")
    for name in parts:
        resolve_part(name)  # PartError (422) names the known parts
    cfg["fill_cache_dir"] = "default"
    known = set(EnvConfig.__dataclass_fields__)
    options = {k: v for k, v in cfg.items() if k in known}
    options.update(overrides)
    return EnvConfig(
        scene=SceneConfig(parts=parts, carrier=carrier, friction=scene.get("friction", 0.6)),
        **options,
    )


def env_for_snapshot(snapshot: Snapshot, **overrides: Any) -> BinPickingEnv:
    return BinPickingEnv(env_config_for(snapshot, **overrides))


def top_view_png(snapshot: Snapshot, size: int = 256) -> bytes:
    """A top view of the bin (`twin.perception.thumbnail`): walls, parts, the cloud if any.

    A snapshot that still cannot be drawn (it passed the load checks) is a 422, never a 500.
    """
    try:
        return perception_top_view(snapshot, size)
    except (IndexError, KeyError, TypeError, ValueError, AttributeError) as exc:
        why = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise Invalid(f"this scene's snapshot cannot be drawn: {why}") from None
