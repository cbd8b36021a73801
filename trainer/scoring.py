"""Scoring on the test scenes: a run's deployed and final policies, and the reference rows.

Every method, seed and reference controller of an experiment meets the same test scenes: the
first `n` seeds of the test range (`trainer.evaluate.SEED_RANGES["eval"]`, 3,000,000 on, the
range `bench/controllers.py` uses), each a freshly settled fill, made once per process and
restored from its snapshot afterwards (`trainer.validation.Scenes`). Deterministic actions,
dense shaping off: the return is the sparse outcome.

Reference rows (issue 14): the scripted demonstrator (`twin.demonstrator`, sees the true
scene), `lunge` and `line-up` (`twin.controllers`, observation only). A learned policy that
does not beat line-up has not earned its place.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from trainer.evaluate import Evaluation, summarize
from trainer.validation import Scenes, shared_scenes

REFERENCES = ("demonstrator", "lunge", "line-up")


def file_hash(path: Path) -> str:
    """The first 12 hex digits of a file's SHA-256 (names a policy by its content)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def scenes_for(env_id: str, kwargs: dict[str, Any], n: int) -> Scenes:
    """The first `n` test scenes of an env, made once per process."""
    return shared_scenes(env_id, kwargs, "eval", n)


def score_policy(path: str | Path, scenes: Scenes) -> Evaluation:
    """A local SB3 zip (the run's own file) on the scenes, deterministic actions."""
    from trainer.train import load_model

    model = load_model(path)
    episodes = scenes.play(lambda obs: model.predict(obs, deterministic=True)[0])
    return summarize(str(path), episodes)


def reference_controllers(env: Any, choose_held: bool = True) -> dict[str, Any]:
    """The three reference controllers, built for `env` (a twin); the demonstrator grasps as
    the one that recorded the demos (`choose_held`: the experiment's `--demo-grasp`)."""
    from twin.controllers import LineUpController, LungeController
    from twin.demonstrator import DemonstratorConfig, ScriptedDemonstrator

    base = env.unwrapped
    cfg = base.config
    return {
        "demonstrator": ScriptedDemonstrator(
            base, DemonstratorConfig(choose_held=choose_held), seed=0
        ),
        "lunge": LungeController(cfg.max_translation, cfg.max_rotation),
        "line-up": LineUpController(cfg.max_translation, cfg.max_rotation),
    }


def score_references(
    env_id: str, kwargs: dict[str, Any], n: int, choose_held: bool = True
) -> dict[str, Evaluation]:
    """Each reference controller on the first `n` test scenes of the env."""
    scenes = scenes_for(env_id, kwargs, n)
    controllers = reference_controllers(scenes.env, choose_held)
    return {
        name: summarize(name, scenes.play(c.act, reset=c.reset)) for name, c in controllers.items()
    }


def score_run(run_dir: Path, env_id: str, kwargs: dict[str, Any], n: int) -> dict[str, Any]:
    """Test evaluations of a run's deployed (`policy.zip`) and final (`final/`) policies,
    stored in `run_dir/test.json` and read back when the policies and `n` are unchanged."""
    path = run_dir / "test.json"
    key = {
        "n": n,
        "deployed": file_hash(run_dir / "policy.safetensors"),
        "final": file_hash(run_dir / "final" / "policy.safetensors"),
    }
    if path.exists():
        stored = json.loads(path.read_text())
        if stored.get("key") == key:
            return stored
    scenes = scenes_for(env_id, kwargs, n)
    result = {
        "key": key,
        "deployed": score_policy(run_dir / "policy.zip", scenes).to_dict(),
        "final": score_policy(run_dir / "final" / "policy.zip", scenes).to_dict(),
    }
    path.write_text(json.dumps(result))
    return result
