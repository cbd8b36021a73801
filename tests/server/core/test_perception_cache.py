"""The studio's model cache: built-in models warmed in a background thread, then only hits;
bounded (the oldest goes first); a refused model file is not kept."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.core.perception_cache import BUILTIN_DEFAULT, PerceptionCache
from twin.perception.errors import PerceptionError


def test_warming_in_the_background_builds_the_builtin_parts_once(tmp_path: Path):
    cache = PerceptionCache()
    thread = cache.warm_in_background()
    assert cache.warm_in_background() is thread  # one warm-up per cache
    thread.join(timeout=600)
    assert not thread.is_alive()
    assert cache.stats() == {"entries": 3, "builds": 3, "hits": 0}
    models = cache.part_models(None, tmp_path)  # no model named: the CLI's three
    assert list(models) == list(BUILTIN_DEFAULT)
    assert cache.builds == 3 and cache.hits == 3
    assert "lookup" in vars(models["shifting_rod"])  # primed: a warm call builds no table


def test_the_cache_is_bounded_and_keeps_no_failure(tmp_path: Path):
    cache = PerceptionCache(size=1)
    rod = cache.part_models({"rod": "shifting_rod"}, tmp_path)["rod"]
    assert cache.part_models({"rod": "shifting_rod"}, tmp_path)["rod"] is rod
    cache.part_models({"disc": "flange_disc"}, tmp_path)
    assert len(cache) == 1 and cache.builds == 2
    assert cache.part_models({"rod": "shifting_rod"}, tmp_path)["rod"] is not rod  # evicted
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"solid nothing\nendsolid nothing\n")
    with pytest.raises(PerceptionError):
        cache.part_models({"bad": bad}, tmp_path)
    assert cache.builds == 3 and len(cache) == 1
