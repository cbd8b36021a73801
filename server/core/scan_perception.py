"""An uploaded scan through the CLI's perception path, with the studio's cached models.

Both scan routes come here: ``POST /api/scenes`` rebuilds the scan as a stored physics twin
(`upload_scene`), ``POST /api/perceive`` only returns the estimates (`perceive_scan`). The
estimator is `twin.perception.pipeline.make_estimator`, as in `avstudio perceive`, so one scan
gives the same parts on the CLI, through the CLI's ``--studio`` mode and in an upload; the
part and container models come from the studio's `PerceptionCache`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.core.perception_cache import PerceptionCache
from server.core.scenes import model_labels


@dataclass
class ScanOptions:
    """The form fields of a scan upload, checked by the route (`server.web.scan_form`)."""

    depth_scale: float | None = None
    intrinsics: tuple[float, float, float, float] | None = None
    bin_mode: str = "auto"
    bin_model: str | None = None
    roi: str | None = None
    color: bytes | None = None
    min_confidence: float = 0.35
    units: str = "m"  # of a cloud file
    drop_invalid: bool = False


def observation_kwargs(data: bytes, filename: str, options: ScanOptions) -> dict[str, Any]:
    """`twin.perception.generate.load_observation` arguments for an uploaded file."""
    kwargs: dict[str, Any] = {"filename": filename, "roi": options.roi}
    if filename.lower().endswith(".png"):
        kwargs.update(
            depth_bytes=data,
            depth_scale=options.depth_scale,
            intrinsics=options.intrinsics,
            color=options.color,
        )
    else:
        kwargs.update(cloud_bytes=data, units=options.units, drop_invalid=options.drop_invalid)
        if options.intrinsics is not None:
            kwargs["intrinsics"] = options.intrinsics
    return kwargs


def estimator_for(cache: PerceptionCache, options: ScanOptions, models_dir: Path) -> Any:
    """The CLI's estimator for these options, the container mesh from the cache."""
    from twin.perception.pipeline import make_estimator

    container = cache.container(options.bin_model, models_dir) if options.bin_model else None
    return make_estimator(
        options.bin_mode,
        container,
        color=options.color is not None,
        min_confidence=options.min_confidence,
    )


def perceive_scan(
    cache: PerceptionCache,
    data: bytes,
    filename: str,
    options: ScanOptions,
    models: dict[str, Any],
    models_dir: Path,
) -> dict[str, Any]:
    """Estimates for one scan, nothing stored: the JSON of ``avstudio perceive --json`` plus
    the request's own costs (``server_s``: reading the file, getting the models)."""
    from twin.perception.generate import load_observation

    t0 = time.perf_counter()
    observation = load_observation(**observation_kwargs(data, filename, options))
    t1 = time.perf_counter()
    part_models = cache.part_models(models, models_dir)
    estimator = estimator_for(cache, options, models_dir)
    t2 = time.perf_counter()
    result = estimator.estimate(observation, list(part_models.values()))
    return {
        "n_points": result.n_points,
        "timings_s": {k: round(v, 4) for k, v in result.timings.items()},
        "parts": [e.to_dict() for e in result.estimates],
        "total_s": round(result.total_time, 4),
        "estimator": result.estimator,
        "models": model_labels(part_models, models_dir),
        "server_s": {"load": round(t1 - t0, 4), "models": round(t2 - t1, 4)},
        "cache": cache.stats(),
    }


def upload_scene(
    cache: PerceptionCache,
    data: bytes,
    filename: str,
    options: ScanOptions,
    models: dict[str, Any],
    models_dir: Path,
    store: Any,
) -> str:
    """Perceive an uploaded scan, rebuild it as a physics twin, store it: the new scene id."""
    from twin.perception.generate import snapshot_from_files, store_snapshot
    from twin.snapshot_check import check_snapshot

    kwargs = observation_kwargs(data, filename, options)
    part_models = cache.part_models(models, models_dir)  # the built-in parts when none named
    kwargs["models"] = part_models
    kwargs["estimator"] = estimator_for(cache, options, models_dir)
    snapshot = snapshot_from_files(**kwargs)  # PerceptionError → 422
    snapshot.meta["perception"]["models"] = model_labels(part_models, models_dir)
    check_snapshot(snapshot)  # e.g. more part slots than a scene may hold → 422
    return store_snapshot(store, snapshot)
