"""``avstudio demos``: demos_store's commands with the studio's policy versions plugged in.

`demos_store` cannot read the policy registry or the inference stats (it imports nothing above
it), so ``demos effort`` and ``demos export`` ask `demos_store.effort_versions.versions_for`,
which this module points at `server.core.effort.data_dir_versions`: the versions under
``<data>/policies`` with their success in ``<data>/inference.sqlite``.
"""

from __future__ import annotations

from demos_store.cli import demos_app
from demos_store.effort_versions import set_version_source
from server.core.effort import data_dir_versions

set_version_source(data_dir_versions)

__all__ = ["demos_app"]
