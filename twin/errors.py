"""The twin's one error root: every error it raises on purpose is a `TwinError`.

The subclasses live beside the code that raises them: `PartError` (twin.parts: a part
definition, a part file or a part list), `EnvConfigError` (twin.env_config), `SnapshotError`
(twin.snapshot_check), `NpzError` (twin.npz), `PerceptionError` (twin.perception.errors).
Each is bad input and also a `ValueError`. A bare `ValueError` or `RuntimeError` from the
twin is a bug of the caller or of the twin, not a refusal of input.
"""

from __future__ import annotations


class TwinError(Exception):
    """Base class of every error the twin raises on purpose."""
