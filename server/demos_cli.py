"""``avstudio demos``: demos_store's commands with the studio's policy versions plugged in.

`demos_store` cannot read the policy registry or the inference stats (it imports nothing above
it), so ``demos effort`` and ``demos export`` ask `demos_store.effort_versions.versions_for`,
which this module points at `server.core.effort.data_dir_versions`: the versions under
``<data>/policies`` with their success in ``<data>/inference.sqlite``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from demos_store.cli import demos_app
from demos_store.effort_versions import VersionInput, set_version_source


def studio_versions(data_dir: Path) -> Sequence[VersionInput]:
    """Imported when effort or export runs, so `demos list` stays as quick as before."""
    from server.core.effort import data_dir_versions

    return data_dir_versions(data_dir)


set_version_source(studio_versions)

__all__ = ["demos_app", "studio_versions"]
