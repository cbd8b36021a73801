"""The perception pipeline: ``perceive(observation, models)`` runs an estimator (default: the
classical one) and returns a :class:`PerceptionResult`: one :class:`Estimate` per detected part,
with its class, confidence and pose (model → camera), plus the time each stage took.

The data types live in :mod:`twin.perception.data`; they are re-exported here.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from twin.perception.data import BinPrior, Estimate, Observation, PerceptionResult
from twin.perception.errors import PerceptionError
from twin.perception.estimator import ClassicalEstimator, PoseEstimator
from twin.perception.models import PartModel, get_model

__all__ = [
    "BinPrior",
    "Estimate",
    "Observation",
    "PerceptionResult",
    "make_estimator",
    "perceive",
    "resolve_models",
]

BIN_MODES = ("auto", "planes", "none")


def make_estimator(
    bin_mode: str = "auto", container: Any = None, *, color: bool = False, **kwargs: Any
) -> PoseEstimator:
    """The estimator for a scan: how to find an unknown bin (``auto``: from its walls,
    ``planes``: the old large-plane removal, ``none``), a known container mesh, and the RGB-D
    estimator when a colour image comes with the depth. The CLI and the studio's upload both
    build theirs here, so a scan gives the same parts on either path."""
    if bin_mode not in BIN_MODES:
        raise PerceptionError(f"bin mode must be one of {', '.join(BIN_MODES)}, not {bin_mode!r}")
    if color:
        from twin.perception.rgbd import RgbdEstimator

        return RgbdEstimator(bin=bin_mode, container=container, **kwargs)
    return ClassicalEstimator(bin=bin_mode, container=container, **kwargs)


def resolve_models(
    models: Mapping[str, Any] | Iterable[Any] | None, default: Iterable[str] = ()
) -> list[PartModel]:
    """PartModels from ``{name: path | built-in name | PartModel}`` or a list of names/models."""
    if models is None:
        models = list(default)
    out: list[PartModel] = []
    items = models.items() if isinstance(models, Mapping) else [(None, m) for m in models]
    for name, source in items:
        if isinstance(source, PartModel):
            out.append(source)
        elif source is None or source == "" or source == name:
            out.append(get_model(name))
        else:
            units = "m"
            if isinstance(source, tuple):
                source, units = source
            out.append(get_model(source, name, units=units))
    if not out:
        raise PerceptionError("no part models given: name at least one (e.g. shifting_rod)")
    names = [m.name for m in out]
    if len(set(names)) != len(names):
        raise PerceptionError(f"model names must be unique, got {names}")
    return out


def perceive(
    observation: Observation, models: Any, estimator: PoseEstimator | None = None
) -> PerceptionResult:
    """Detect the known parts in ``observation`` (see :mod:`twin.perception.estimator`)."""
    estimator = estimator or ClassicalEstimator()
    return estimator.estimate(observation, resolve_models(models))
