"""The version rule: a registered env id keeps its reward, observation and action defaults."""

from __future__ import annotations

import dataclasses

import gymnasium
import pytest

import twin
from twin import versions
from twin.env_config import EnvConfig
from twin.env_v2 import BinPickingEnvV2


def _entry_class(env_id: str) -> type:
    module, name = gymnasium.spec(env_id).entry_point.split(":")
    return getattr(__import__(module, fromlist=[name]), name)


def test_every_registered_version_has_its_fingerprint():
    ours = sorted(i for i in gymnasium.registry if i.startswith("avstudio/"))
    assert ours == sorted(twin.ENV_FINGERPRINTS)


@pytest.mark.parametrize("env_id", sorted(twin.ENV_FINGERPRINTS))
def test_defaults_match_the_registered_version(env_id):
    found = versions.env_fingerprint(_entry_class(env_id))
    assert found == twin.ENV_FINGERPRINTS[env_id], (
        f"a reward, observation or action default of {env_id} changed (fingerprint {found}): "
        "keep that version's defaults and register the change as a new id (see twin.versions)"
    )


def test_a_changed_reward_default_changes_the_fingerprint(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class Richer(EnvConfig):
        success_reward: float = 2.0

    before = versions.env_fingerprint(twin.BinPickingEnv)
    monkeypatch.setattr(versions, "EnvConfig", Richer)
    assert versions.env_fingerprint(twin.BinPickingEnv) != before


def test_a_changed_constructor_default_changes_the_fingerprint():
    class Greedier(BinPickingEnvV2):
        def __init__(self, config=None, render_mode=None, *, gamma: float = 0.9, **kw):
            super().__init__(config, render_mode, gamma=gamma, **kw)

    assert versions.env_defaults(Greedier)["arguments"]["gamma"] == 0.9
    assert versions.env_fingerprint(Greedier) != versions.env_fingerprint(BinPickingEnvV2)


def test_where_the_cache_lives_is_no_version():
    assert "fill_cache_dir" not in versions.env_defaults(twin.BinPickingEnv)["config"]
