"""Policies as data: an SB3 policy's tensors in safetensors plus the spec that rebuilds it.

An SB3 `policy.zip` holds cloudpickled entries that `load` unpickles: whoever wrote the zip runs
code in the loader. So a stored policy is two data files instead:

    policy.safetensors   the policy network's `state_dict` (safetensors: a JSON header + raw
                         tensors, nothing executable)
    policy.json          {"kind": "avstudio-policy-spec", "version": 1, "policy_class":
                         "ActorCriticPolicy" | "SACPolicy" | "RLPDPolicy", "observation_space": BOX,
                         "action_space": BOX} with BOX = {"type": "Box", "shape": [...],
                         "dtype": "float32", "low": [...], "high": [...]} ("inf" / "-inf" for
                         unbounded entries)

and the run's `config.yaml` (its `network_settings`) says the layer sizes and activation. `rebuild`
constructs a fresh `ActorCriticPolicy` (PPO), `SACPolicy` (SAC) or `RLPDPolicy` (SAC with
`rlpd`: the ensemble critic, `trainer.rlpd`) from these and loads the
tensors strictly (every name and shape must match). `LoadedPolicy` wraps the result.

`from_sb3_zip` is the one place that reads an SB3 zip: for a user's own run directory and the
`avstudio policies convert` command, never for anything that came over a network.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch as th
from gymnasium import spaces
from safetensors import SafetensorError
from safetensors.torch import load as load_tensors
from safetensors.torch import save as save_tensors
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.sac.policies import SACPolicy

from trainer.policy_errors import PolicyDamagedError, PolicyError
from trainer.rlpd import RLPDPolicy

WEIGHTS_FILE = "policy.safetensors"
SPEC_FILE = "policy.json"
SPEC_KIND = "avstudio-policy-spec"
POLICY_CLASSES: dict[str, type[BasePolicy]] = {
    "ActorCriticPolicy": ActorCriticPolicy,
    "SACPolicy": SACPolicy,
    "RLPDPolicy": RLPDPolicy,  # SAC with an ensemble critic (trainer/rlpd.py)
}
DTYPES = ("float32", "float64")
MAX_SPACE_SIZE = 1 << 20  # entries of one space: far beyond any twin, small enough to parse


def space_spec(space: spaces.Space) -> dict[str, Any]:
    """A Box as JSON-safe data (what `box_from_spec` reads back)."""
    if not isinstance(space, spaces.Box) or str(space.dtype) not in DTYPES:
        raise PolicyError(f"only float Box spaces can be stored, got {space}")

    def bound(values: np.ndarray) -> list[float | str]:
        return [float(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf") for v in values]

    return {
        "type": "Box",
        "shape": [int(n) for n in space.shape],
        "dtype": str(space.dtype),
        "low": bound(space.low.reshape(-1)),
        "high": bound(space.high.reshape(-1)),
    }


def box_from_spec(spec: Any, what: str) -> spaces.Box:
    """The Box a `space_spec` describes; `PolicyDamagedError` for anything else."""
    if not isinstance(spec, dict) or spec.get("type") != "Box" or spec.get("dtype") not in DTYPES:
        raise PolicyDamagedError(f"{SPEC_FILE}: {what} is not a float Box")
    shape = spec.get("shape")
    if (
        not isinstance(shape, list)
        or not 1 <= len(shape) <= 4
        or not all(isinstance(n, int) and 0 < n <= MAX_SPACE_SIZE for n in shape)
        or math.prod(shape) > MAX_SPACE_SIZE
    ):
        raise PolicyDamagedError(f"{SPEC_FILE}: {what} has an invalid shape {shape!r}")

    def bound(name: str) -> np.ndarray:
        values = spec.get(name)
        if not isinstance(values, list) or len(values) != math.prod(shape):
            raise PolicyDamagedError(f"{SPEC_FILE}: {what}.{name} does not match its shape")
        out = []
        for v in values:
            number = isinstance(v, int | float) and not isinstance(v, bool)
            if v in ("inf", "-inf") or (number and math.isfinite(v)):
                out.append(float(v))
            else:
                raise PolicyDamagedError(f"{SPEC_FILE}: {what}.{name} holds {v!r}")
        return np.asarray(out, dtype=spec["dtype"]).reshape(shape)

    low, high = bound("low"), bound("high")
    if not np.all(low <= high):
        raise PolicyDamagedError(f"{SPEC_FILE}: {what} has low > high")
    return spaces.Box(low, high, tuple(shape), dtype=spec["dtype"])


def policy_spec(policy: BasePolicy) -> dict[str, Any]:
    """The `policy.json` of an SB3 policy object."""
    name = type(policy).__name__
    if POLICY_CLASSES.get(name) is not type(policy):
        raise PolicyError(f"cannot store a {name}: only {', '.join(POLICY_CLASSES)}")
    return {
        "kind": SPEC_KIND,
        "version": 1,
        "policy_class": name,
        "observation_space": space_spec(policy.observation_space),
        "action_space": space_spec(policy.action_space),
    }


def policy_weights(policy: BasePolicy) -> bytes:
    """The policy's `state_dict` as safetensors bytes (copies: shared tensors are fine)."""
    state = {k: v.detach().cpu().contiguous().clone() for k, v in policy.state_dict().items()}
    return save_tensors(state)


def policy_files(policy_or_model: Any) -> tuple[bytes, dict[str, Any]]:
    """(weights, spec) of an SB3 algorithm (its `.policy`) or policy, in this process."""
    policy = getattr(policy_or_model, "policy", policy_or_model)
    return policy_weights(policy), policy_spec(policy)


def save_policy(policy_or_model: Any, folder: str | Path) -> None:
    """Write `policy.safetensors` and `policy.json` into `folder` (e.g. a run directory)."""
    weights, spec = policy_files(policy_or_model)
    folder = Path(folder)
    (folder / WEIGHTS_FILE).write_bytes(weights)
    (folder / SPEC_FILE).write_text(json.dumps(spec))


def from_sb3_zip(path: str | Path) -> tuple[bytes, dict[str, Any]]:
    """(weights, spec) of a local SB3 `policy.zip`. This unpickles: only for the user's own
    files (a run directory, `avstudio policies convert`), never for received ones."""
    from trainer.train import load_model

    try:
        model = load_model(path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a bad zip
        raise PolicyDamagedError(f"cannot load {Path(path).name}: {exc}") from None
    return policy_files(model)


def parse_spec(text: str | bytes | dict[str, Any]) -> dict[str, Any]:
    """A checked `policy.json`: its kind, class and both spaces."""
    try:
        spec = json.loads(text) if isinstance(text, str | bytes) else dict(text)
    except (ValueError, TypeError) as exc:
        raise PolicyDamagedError(f"{SPEC_FILE} is not JSON: {exc}") from None
    if not isinstance(spec, dict) or spec.get("kind") != SPEC_KIND or spec.get("version") != 1:
        raise PolicyDamagedError(f"{SPEC_FILE} is not an {SPEC_KIND} (version 1)")
    if spec.get("policy_class") not in POLICY_CLASSES:
        raise PolicyDamagedError(f"{SPEC_FILE}: unknown policy_class {spec.get('policy_class')!r}")
    box_from_spec(spec.get("observation_space"), "observation_space")
    box_from_spec(spec.get("action_space"), "action_space")
    return spec


def rebuild(
    weights: bytes, spec: str | bytes | dict[str, Any], config: Any, device: str = "cpu"
) -> BasePolicy:
    """A fresh SB3 policy shaped by `spec` (`policy.json`, as text or parsed) and `config`,
    holding exactly `weights`."""
    from trainer.ppo import HybridPPO
    from trainer.train import algorithm_kwargs

    spec = parse_spec(spec)
    cls, kwargs = algorithm_kwargs(config)
    wanted = "ActorCriticPolicy" if cls is HybridPPO else cls.policy_aliases["MlpPolicy"].__name__
    if spec["policy_class"] != wanted:
        raise PolicyDamagedError(
            f"{SPEC_FILE} holds a {spec['policy_class']}, config.yaml trains a {wanted}"
        )
    observation = box_from_spec(spec["observation_space"], "observation_space")
    action = box_from_spec(spec["action_space"], "action_space")
    policy_cls = POLICY_CLASSES[wanted]
    policy = policy_cls(
        observation, action, lambda _: 0.0, use_sde=False, **kwargs["policy_kwargs"]
    )
    try:
        state = load_tensors(bytes(weights))
        policy.load_state_dict(state, strict=True)
    except (SafetensorError, RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyDamagedError(f"{WEIGHTS_FILE} does not fit the network: {first}") from None
    policy.set_training_mode(False)
    return policy.to(device)


class LoadedPolicy:
    """A version ready to act: `act(obs)` is the policy's deterministic (mean) action."""

    def __init__(self, info: Any, model: BasePolicy, config: Any, path: Path) -> None:
        self.info, self.model, self.config, self.path = info, model, config, path
        self.version: str = info.version
        self.env_id: str = config.env.id
        self.env_kwargs: dict[str, Any] = dict(config.env.kwargs)
        self.observation_shape = tuple(model.observation_space.shape or ())
        self.action_space = model.action_space

    def act(self, obs: Any) -> np.ndarray:
        """The action for one observation (or a batch of them), in the env's action space."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != self.observation_shape and obs.shape[1:] != self.observation_shape:
            raise PolicyError(
                f"policy {self.version} observes shape {self.observation_shape}, got {obs.shape}"
            )
        with th.no_grad():
            action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def make_env(self, dense_reward: bool = False) -> Any:
        """The env this policy trained in (its config's id and kwargs), shaping off by default."""
        from trainer.train import make_env

        try:
            env = make_env(self.env_id, dict(self.env_kwargs))
        except gymnasium.error.Error as exc:  # e.g. trained in a twin version no longer here
            raise PolicyError(
                f"policy {self.version} acts in {self.env_id}, which cannot be made here "
                f"({exc}): train a new version"
            ) from None
        if hasattr(env.unwrapped, "set_dense_reward"):
            env.unwrapped.set_dense_reward(dense_reward)
        return env
