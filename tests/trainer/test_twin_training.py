"""Short training runs of the three methods on the real twin, `avstudio/BinPicking-v1`."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from tests.trainer.support import DenseLog, small_config
from trainer.train import train

twin = pytest.importorskip("twin")
from tests.trainer.twin_demos import demonstrator_demos  # noqa: E402

ENV_KWARGS = {"pool_size": 4, "fill_cache_dir": None}  # a few fills, in memory only


@pytest.fixture(scope="module")
def twin_demos() -> SimpleNamespace:
    """Scripted-demonstrator episodes; row i is the action the demonstrator took in obs[i]."""
    return demonstrator_demos(twin.ENV_ID, ENV_KWARGS, 6)


@pytest.mark.parametrize("method", ["rl", "rl_il", "ref"])
def test_each_method_trains_on_the_twin(method, twin_demos, tmp_path):
    config = small_config(method, steps=1536, **{"env.kwargs": ENV_KWARGS})
    assert config.env.id == twin.ENV_ID
    dense = DenseLog()
    demos = twin_demos if config.uses_demos else None
    result = train(config, out_dir=tmp_path, demos=demos, progress_bar=False, callbacks=[dense])

    assert result.model.num_timesteps == 1536
    assert (tmp_path / "policy.zip").is_file()
    assert len(result.metrics["curve"]) >= 2
    # the twin's own flag, reached through the VecEnv and its wrappers
    assert all(all(flags) for steps, flags in dense.log if steps < 1024)
    assert all(not any(flags) for steps, flags in dense.log if steps >= 1024)
    assert result.model.get_env().get_attr("dense_reward") == [False, False]
    if method != "rl":
        assert result.model.bc is not None and result.model.gail is not None
