"""Part and container models built once per studio process: the warm path of issue 18.

Building a part model (surface samples, symmetry search, k-d tree, the nearest-sample table)
takes about a second per part, longer than estimating a small scan; `avstudio perceive` pays
it on every run. The studio keeps what it built in a small LRU keyed by the model's source
(built-in part name, or the mesh file's resolved path, modification time and unit), so a scan
posted to a running studio costs only the estimation. A file edited in place gets a new key
(its mtime changed) and is rebuilt; the oldest entry goes first once ``size`` are held.

``builds`` / ``hits`` count misses and hits: tests read them to tell that a second call built
nothing (never timing).
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from server.core.scenes import container_file

log = logging.getLogger(__name__)

BUILTIN_DEFAULT = ("shifting_rod", "flange_disc", "l_bracket")  # the CLI's default models
CACHE_SIZE = 16  # models and containers held; a request names at most 8 models + 1 container

# what the estimators derive from a model on first use; built once here so a warm call
# does not pay them (the nearest-sample table alone is ~0.3 s a model)
_PRIMED = ("tree", "lookup", "faces", "near_symmetries", "principal", "diameter", "centre")


class PerceptionCache:
    """Thread-safe bounded LRU of built `PartModel` and `ContainerModel` objects."""

    def __init__(self, size: int = CACHE_SIZE) -> None:
        self.size = size
        self.builds = 0  # entries built (misses)
        self.hits = 0
        self._entries: OrderedDict[tuple, Any] = OrderedDict()
        self._lock = threading.Lock()  # the table
        self._build_lock = threading.Lock()  # one build at a time: two misses build once
        self._warming: threading.Thread | None = None

    def _get(self, key: tuple, build: Callable[[], Any]) -> Any:
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                return self._entries[key]
        with self._build_lock:
            with self._lock:  # another request built it while this one waited
                if key in self._entries:
                    self._entries.move_to_end(key)
                    self.hits += 1
                    return self._entries[key]
            value = build()  # PerceptionError (unreadable, wrong size) → 422, nothing kept
            with self._lock:
                self.builds += 1
                self._entries[key] = value
                while len(self._entries) > self.size:
                    self._entries.popitem(last=False)
            return value

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def stats(self) -> dict[str, int]:
        with self._lock:
            return {"entries": len(self._entries), "builds": self.builds, "hits": self.hits}

    # -- part models ---------------------------------------------------------------------
    def part_models(self, models: dict[str, Any] | None, models_dir: Path) -> dict[str, Any]:
        """PartModels for parsed ``model`` fields (`server.core.scenes.parse_models`: None =
        built-in by name, a built-in part name, a file ``Path`` or ``(Path, unit)``); the
        three built-in parts when none are given."""
        if not models:
            models = dict.fromkeys(BUILTIN_DEFAULT)
        return {name: self._part(name, source, models_dir) for name, source in models.items()}

    def _part(self, name: str, source: Any, models_dir: Path) -> Any:
        from twin.perception.models import get_model

        if source is None or isinstance(source, str):
            part = source or name
            return self._get(("builtin", name, part), lambda: _primed(get_model(part, name)))
        path, unit = source if isinstance(source, tuple) else (source, "m")
        label = f"models/{path.relative_to(models_dir.resolve()).as_posix()}"
        key = ("file", name, str(path), _mtime(path), unit)
        return self._get(key, lambda: _primed(get_model(path, name, units=unit, label=label)))

    # -- containers ----------------------------------------------------------------------
    def container(self, item: str, models_dir: Path) -> Any:
        """The ``bin_model`` field ``FILE[:unit]`` (in the models folder) as a ContainerModel."""
        from twin.perception.container import ContainerModel

        path, unit = container_file(item, models_dir)  # Invalid → 422, same message as before
        key = ("container", str(path), _mtime(path), unit)
        return self._get(key, lambda: ContainerModel.from_file(path, unit))

    # -- warming -------------------------------------------------------------------------
    def warm(self, names: Iterable[str] = BUILTIN_DEFAULT) -> None:
        """Build the built-in part models now (what the first scan would otherwise pay)."""
        for name in names:
            self._part(name, None, Path("."))

    def warm_in_background(self, names: Iterable[str] = BUILTIN_DEFAULT) -> threading.Thread:
        """`warm` in a daemon thread, so the studio's start never waits for it."""
        if self._warming is not None:
            return self._warming
        names = tuple(names)

        def run() -> None:
            try:
                self.warm(names)
            except Exception:  # a warm-up failure must not take the studio down
                log.exception("warming the perception models failed")

        self._warming = threading.Thread(target=run, name="perception-warm", daemon=True)
        self._warming.start()
        return self._warming


def _mtime(path: Path) -> int:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return 0  # vanished since it was resolved: the build reports it


def _primed(model: Any) -> Any:
    for attr in _PRIMED:
        getattr(model, attr)
    return model
