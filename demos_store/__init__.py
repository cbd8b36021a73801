"""demos_store: episodes, scene snapshots and the fault queue, crash-safe on disk and on Zenoh.

Public surface: :class:`Episode`, :func:`encode`, :func:`decode`, :class:`DemoStore`
(with ``store.faults``), :class:`EpisodeFilter`, :func:`build_dataset` and the typed errors.
Zenoh streaming lives in :mod:`demos_store.stream`, Minari export in :mod:`demos_store.export`
(both imported on demand so the core needs only numpy and the standard library).
"""

from demos_store.datasets import Part, TrainingArrays, build_dataset
from demos_store.episode import LABELS, MODES, SCHEMA_VERSION, STATUSES, Episode, decode, encode
from demos_store.errors import (
    BlobError,
    ClaimError,
    ConflictError,
    EpisodeFormatError,
    InvalidTransitionError,
    NotFoundError,
    SchemaVersionError,
    SelectionError,
    StoreError,
)
from demos_store.faults import Claim, Fault, FaultQueue
from demos_store.records import EpisodeFilter, EpisodeRecord
from demos_store.store import DemoStore

__all__ = [
    "LABELS",
    "MODES",
    "SCHEMA_VERSION",
    "STATUSES",
    "BlobError",
    "Claim",
    "ClaimError",
    "ConflictError",
    "DemoStore",
    "Episode",
    "EpisodeFilter",
    "EpisodeFormatError",
    "EpisodeRecord",
    "Fault",
    "FaultQueue",
    "InvalidTransitionError",
    "NotFoundError",
    "Part",
    "SchemaVersionError",
    "SelectionError",
    "StoreError",
    "TrainingArrays",
    "build_dataset",
    "decode",
    "encode",
]
