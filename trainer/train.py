"""One training run from a method config: env, algorithm, callbacks, outputs.

`train(config, env, steps, seed, out_dir, demos)` writes into `out_dir`:

- `policy.safetensors` + `policy.json`: the **deployed** policy as data (tensors, class and
  spaces; see `trainer.policy_model`): what `PolicyRegistry.add_run` reads and what travels.
  With validation on (`validation` in the config, the default) it is the checkpoint with the
  best validation success (`trainer.validation`), else the final policy
- `policy.zip`: the deployed SB3 model, for this machine only (`load_model` unpickles it)
- `final/policy.{zip,safetensors,json}`: the final policy (the last step of the run)
- `best/`: the validated best so far, with `validated.json` (kept for resuming)
- `config.yaml`: the config as run (steps, seed, env and n_envs overrides applied)
- `metrics.json`: per-rollout training reward / length / success curve (see `TrainingMetrics`),
  `validation` (one point per validated checkpoint) and `deployed` (which step, its
  validation figure)
- `checkpoints/step_<N>.zip`: rotating checkpoints, for `resume=True`
- `tb/`: TensorBoard logs (bc/*, gail/*, reward/*, train/*, rollout/*, validation/*)
"""

from __future__ import annotations

import importlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from stable_baselines3.sac.policies import SACPolicy

from trainer.callbacks import (
    DenseRewardSchedule,
    RotatingCheckpoint,
    TrainingMetrics,
    list_checkpoints,
)
from trainer.config import PPOHyperparameters, TrainerConfig, dump_config, load_config
from trainer.demos import load_npz
from trainer.guide import numpy_actor
from trainer.hybrid import HybridMixin
from trainer.jsrl import JSRLCurriculum, JSRLRollIn
from trainer.policy_model import save_policy
from trainer.ppo import HybridPPO
from trainer.rlpd import RLPDSAC, RLPDPolicy
from trainer.sac import HybridSAC
from trainer.validation import FINAL, ValidatedCheckpoints, deploy

EnvSpec = str | Callable[[], gym.Env]
ACTIVATIONS = {"tanh": th.nn.Tanh, "relu": th.nn.ReLU, "swish": th.nn.SiLU}


@dataclass
class TrainResult:
    """What a run produced."""

    model: HybridMixin  # the final model (the deployed one is `policy_path`)
    out_dir: Path
    policy_path: Path  # the deployed policy.zip
    metrics: dict[str, Any]
    final_path: Path | None = None


def ensure_registered(env_id: str) -> None:
    """Import the package that registers `env_id` (`import twin` for "avstudio/...")."""
    if env_id in gym.registry or ":" in env_id:
        return
    if env_id.startswith("avstudio/"):
        importlib.import_module("twin")


def build_vec_env(
    env: EnvSpec,
    n_envs: int,
    seed: int,
    vec_env: str = "dummy",
    env_kwargs: dict | None = None,
    inner_wrapper: Callable[[gym.Env], gym.Env] | None = None,
) -> VecEnv:
    """`n_envs` Monitor-wrapped copies, seeded `seed, seed + 1, ...`; `inner_wrapper` goes
    between the env and Monitor (JSRL's roll-in: Monitor then sees the learner's steps)."""
    factory = partial(make_env, env, env_kwargs or {}) if isinstance(env, str) else env
    if inner_wrapper is not None:
        factory = partial(_wrapped, factory, inner_wrapper)
    vec_cls = SubprocVecEnv if vec_env == "subproc" else DummyVecEnv
    return make_vec_env(factory, n_envs=n_envs, seed=seed, vec_env_cls=vec_cls)


def _wrapped(factory: Callable[[], gym.Env], wrapper: Callable[[gym.Env], gym.Env]) -> gym.Env:
    return wrapper(factory())


def make_env(env_id: str, kwargs: dict[str, Any]) -> gym.Env:
    """`gym.make` after registering; module level so subprocess workers can unpickle it."""
    ensure_registered(env_id)
    return gym.make(env_id, **kwargs)


def make_scoring_env(env: EnvSpec, kwargs: dict[str, Any]) -> gym.Env:
    """An env like the training one with dense shaping off: returns are sparse outcomes."""
    made = make_env(env, kwargs) if isinstance(env, str) else env()
    if hasattr(made.unwrapped, "set_dense_reward"):
        made.unwrapped.set_dense_reward(False)
    return made


def algorithm_kwargs(
    config: TrainerConfig,
) -> tuple[type[HybridPPO] | type[HybridSAC] | type[RLPDSAC], dict[str, Any]]:
    """The algorithm class and SB3 arguments a config implies (no env, demos, IL terms)."""
    hp = config.hyperparameters
    net = config.network_settings
    layers = [net.hidden_units] * net.num_layers
    kwargs: dict[str, Any] = {
        "learning_rate": (
            LinearSchedule(hp.learning_rate, 0.0, 1.0)
            if hp.learning_rate_schedule == "linear"
            else ConstantSchedule(hp.learning_rate)
        ),
        "gamma": config.reward_signals.extrinsic.gamma,
        "seed": config.seed,
        "batch_size": hp.batch_size,
    }
    policy_kwargs: dict[str, Any] = {
        "activation_fn": ACTIVATIONS[net.activation],
        "log_std_init": net.log_std_init,
    }
    if isinstance(hp, PPOHyperparameters):
        policy_kwargs["net_arch"] = {"pi": layers, "vf": layers}
        kwargs |= {
            "n_steps": hp.n_steps,
            "n_epochs": hp.n_epochs,
            "gae_lambda": hp.gae_lambda,
            "clip_range": hp.clip_range,
            "ent_coef": hp.ent_coef,
            "vf_coef": hp.vf_coef,
            "max_grad_norm": hp.max_grad_norm,
            "normalize_advantage": hp.normalize_advantage,
            "policy_kwargs": policy_kwargs,
        }
        return HybridPPO, kwargs
    policy_kwargs["net_arch"] = {"pi": layers, "qf": layers}
    kwargs |= {
        "buffer_size": min(hp.buffer_size, config.max_steps),
        "learning_starts": hp.learning_starts,
        "tau": hp.tau,
        "train_freq": hp.train_freq,
        "gradient_steps": hp.gradient_steps,
        "ent_coef": hp.ent_coef,
        "policy_kwargs": policy_kwargs,
    }
    if config.rlpd is not None:  # the ensemble's shape is the policy's: rebuild needs it
        policy_kwargs |= {"n_critics": config.rlpd.n_critics, "layer_norm": config.rlpd.layer_norm}
        return RLPDSAC, kwargs | {"rlpd": config.rlpd.settings()}
    return HybridSAC, kwargs


def build_model(
    config: TrainerConfig,
    venv: VecEnv,
    demos: Any = None,
    tensorboard_log: str | None = None,
    device: str = "cpu",
    verbose: int = 0,
) -> HybridMixin:
    """A HybridPPO / HybridSAC exactly as the config describes it."""
    cls, kwargs = algorithm_kwargs(config)
    if cls is HybridPPO:
        kwargs |= {
            "demo_anchor": config.demo_anchor.settings(config.max_steps)
            if config.demo_anchor is not None
            else None,
            "jsrl": config.jsrl.settings() if config.jsrl is not None else None,
            "log_std_min": config.network_settings.log_std_min,
        }
    return cls(
        "MlpPolicy",
        venv,
        demos=demos,
        behavioral_cloning=config.bc_settings(),
        gail=config.gail_settings(),
        label_weights=config.sample_weights.mapping(),
        tensorboard_log=tensorboard_log,
        device=device,
        verbose=verbose,
        **kwargs,
    )


def load_model(
    path: str | Path, env: Any = None, demos: Any = None, device: str = "cpu", **changes: Any
) -> HybridMixin:
    """Load a `policy.zip` / checkpoint of either algorithm; without demos, for inference only.

    This unpickles the zip: only for files this machine wrote (resuming, local evaluation).
    Anything that crosses a process or network boundary goes through `trainer.policy_model`.

    `changes` replace saved attributes before the model is rebuilt (e.g. `bc_settings=...`).
    """
    data, _, _ = load_from_zip_file(path, device=device, load_data=True)
    if data is None:  # SB3 writes "data" into every zip; a file without it is no model
        raise ValueError(f"{path}: no model data in the zip")
    policy_class = data["policy_class"]
    cls = HybridPPO if not issubclass(policy_class, SACPolicy) else HybridSAC
    cls = RLPDSAC if issubclass(policy_class, RLPDPolicy) else cls
    return cls.load(path, env=env, demos=demos, device=device, **changes)


def train(
    config: TrainerConfig | str | Path,
    env: EnvSpec | None = None,
    steps: int | None = None,
    seed: int | None = None,
    out_dir: str | Path = "runs/train",
    demos: Any = None,
    n_envs: int | None = None,
    *,
    resume: bool = False,
    progress_bar: bool = True,
    verbose: int = 0,
    device: str = "cpu",
    torch_threads: int | None = None,
    callbacks: list[BaseCallback] | None = None,
) -> TrainResult:
    """Train one method for `steps` env steps (default: the config's `max_steps`).

    :param config: a `TrainerConfig` or the path of a method YAML
    :param env: env id or factory; default the config's `env.id`
    :param demos: TrainingArrays-like object or `.npz` path; required when BC or GAIL is on
    :param resume: continue from the newest checkpoint in `out_dir/checkpoints` if there is one
    """
    if not isinstance(config, TrainerConfig):
        config = load_config(config)
    overrides: dict[str, Any] = {"max_steps": steps, "seed": seed, "env.n_envs": n_envs}
    if isinstance(env, str):
        overrides["env.id"] = env
    config = config.with_overrides(**overrides)
    if isinstance(demos, str | Path):
        demos = load_npz(demos)
    if config.uses_demos and demos is None:
        raise ValueError(
            f"method {config.method!r} uses BC / GAIL: pass demos (selection: {config.demos})"
        )
    if torch_threads:
        th.set_num_threads(torch_threads)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out / "checkpoints"
    venv = build_vec_env(
        env if env is not None else config.env.id,
        config.env.n_envs,
        config.seed,
        config.env.vec_env,
        config.env.kwargs,
        inner_wrapper=JSRLRollIn if config.jsrl is not None else None,
    )
    tb = str(out / "tb")
    checkpoints = list_checkpoints(ckpt_dir) if resume else []
    history: list[dict[str, Any]] = []
    validated: list[dict[str, Any]] = []
    if checkpoints:
        start, path = checkpoints[-1]
        # The config as given now decides the IL schedule (e.g. when a run is extended).
        il = {"bc_settings": config.bc_settings(), "gail_settings": config.gail_settings()}
        model = load_model(path, env=venv, demos=demos, device=device, tensorboard_log=tb, **il)
        replay = path.with_suffix(".replay.pkl")
        if replay.exists() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(replay)
        if (out / "metrics.json").exists():
            previous = json.loads((out / "metrics.json").read_text())
            history = [p for p in previous.get("curve", []) if p["timesteps"] <= start]
            validated = previous.get("validation", [])
    else:
        model = build_model(config, venv, demos, tensorboard_log=tb, device=device, verbose=verbose)

    is_ppo = isinstance(config.hyperparameters, PPOHyperparameters)
    meta = {
        "method": config.method,
        "trainer_type": config.trainer_type,
        "env": config.env.id if env is None or isinstance(env, str) else repr(env),
        "seed": config.seed,
        "n_envs": config.env.n_envs,
        "max_steps": config.max_steps,
        "bc_steps": bc.steps if (bc := config.bc_settings()) is not None else None,
        "dense_until": config.dense_reward.switch_step(config.max_steps),
    }
    metrics = TrainingMetrics(
        out / "metrics.json",
        meta,
        min_interval=0 if is_ppo else max(1, config.max_steps // 100),
        history=history,
    )
    cbs: list[BaseCallback] = [
        DenseRewardSchedule(config.dense_reward.switch_step(config.max_steps)),
        RotatingCheckpoint(ckpt_dir, config.checkpoint_interval, config.keep_checkpoints),
        metrics,
    ]
    curriculum = None
    if config.jsrl is not None:  # the BC guide plays the first h steps of each episode
        # the config allows jsrl with PPO only, whose model builds the guide from the demos
        assert isinstance(model, HybridPPO) and model.guide is not None
        venv.env_method("set_guide", numpy_actor(model.guide), config.jsrl.horizon)
        curriculum = JSRLCurriculum(config.jsrl.settings())
        cbs.append(curriculum)
    validation = None
    # one candidate only (no checkpoint before the end): nothing to choose, the final deploys
    if config.validation.enabled and config.max_steps > config.validation.checkpoint_every:
        spec = env if env is not None else config.env.id
        validation = ValidatedCheckpoints(
            out,
            config.validation.checkpoint_every,
            config.validation.episodes,
            (spec, dict(config.env.kwargs))
            if isinstance(spec, str)
            else partial(make_scoring_env, spec, dict(config.env.kwargs)),
            metrics=metrics,
            history=validated,
        )
        cbs.append(validation)
    cbs += callbacks or []
    first_step = model.num_timesteps
    remaining = config.max_steps - first_step
    # PPO learns in whole rollouts: stop at the last one that fits in max_steps
    if isinstance(hp := config.hyperparameters, PPOHyperparameters):
        rollout = hp.n_steps * config.env.n_envs
        remaining = max(remaining // rollout, 1 if remaining > 0 else 0) * rollout
    started, cpu = time.monotonic(), time.process_time()
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=cbs,
            progress_bar=progress_bar,
            reset_num_timesteps=not checkpoints,
            tb_log_name=config.method,
        )
    elif validation is not None:  # nothing left to learn (a finished run resumed): still score
        validation.init_callback(model)
        validation.on_training_start(locals(), globals())
        validation.on_training_end()
    elapsed, cpu = time.monotonic() - started, time.process_time() - cpu
    final = out / FINAL
    final.mkdir(exist_ok=True)
    model.save(final / "policy.zip")
    save_policy(model, final)
    settings = {"checkpoint_every": config.validation.checkpoint_every,
                "episodes": config.validation.episodes}  # fmt: skip
    best = validation.best if validation is not None else None
    metrics.meta |= {
        "wall_time_s": round(elapsed, 3),
        # CPU seconds of this process meanwhile: on a shared machine the wall time measures
        # the other work too, this does not (docs/benchmarks.md "Scale-out")
        "cpu_time_s": round(cpu, 3),
        "fps": round((model.num_timesteps - first_step) / max(elapsed, 1e-9), 1),
        "validation": validation.points if validation is not None else [],
        "deployed": deploy(out, best, model.num_timesteps, settings),
    }
    if curriculum is not None:
        metrics.meta["jsrl"] = curriculum.history
    metrics.write()
    dump_config(config, out / "config.yaml")  # last: policy.zip + config.yaml = a finished run
    venv.close()
    return TrainResult(
        model=model,
        out_dir=out,
        policy_path=out / "policy.zip",
        metrics=metrics.summary(),
        final_path=final / "policy.zip",
    )
