"""N Q-networks as one batched module: every layer is a single `baddbmm` over the ensemble.

RLPD (Ball et al. 2023) wants 10 LayerNorm critics; as 10 separate SB3 MLPs that is 10 small
matmuls per layer and per pass. Here layer l of all N members is one `(N, in, out)` weight
tensor, so a forward pass is `num_layers + 1` batched matmuls whatever N is. Measured on the
project's 2-core CPU at 2 × 128 and batch 256 (docs/benchmarks.md "SAC path") that is no faster
than SB3's separate critics — the arithmetic dominates there — but it is one module to
LayerNorm, save and rebuild.

The members are *initialised* as SB3's `ContinuousCritic` initialises its `qf0, qf1, ...`
(the same `nn.Linear` layers created in the same order, then stacked), so with N = 2 and no
LayerNorm the ensemble starts from exactly SB3's critic weights for a given seed.
`forward(obs, actions)` returns a tuple of N `(B, 1)` tensors like `ContinuousCritic`;
`q_all` returns them stacked `(N, B, 1)`.
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from torch.nn import functional as F


class EnsembleCritic(BaseModel):
    """`n_critics` MLPs Q(s, a) with optional LayerNorm after every hidden Linear layer.

    :param layer_norm: Linear → LayerNorm → activation in every hidden layer (RLPD's critic)
    """

    features_extractor: BaseFeaturesExtractor  # always given (as SB3's ContinuousCritic)

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        layer_norm: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        self.share_features_extractor = share_features_extractor
        self.n_critics = n_critics
        self.layer_norm = layer_norm
        self.activation = activation_fn()
        action_dim = int(spaces.flatdim(action_space))
        sizes = [features_dim + action_dim, *net_arch, 1]
        # SB3's init order: member by member, layer by layer (one nn.Linear each), then stacked
        members = [
            [nn.Linear(sizes[i], sizes[i + 1]) for i in range(len(sizes) - 1)]
            for _ in range(n_critics)
        ]
        self.weights = nn.ParameterList(
            nn.Parameter(th.stack([m[i].weight.detach().T for m in members]).contiguous())
            for i in range(len(sizes) - 1)
        )
        self.biases = nn.ParameterList(
            nn.Parameter(th.stack([m[i].bias.detach() for m in members]).unsqueeze(1))
            for i in range(len(sizes) - 1)
        )
        hidden = sizes[1:-1] if layer_norm else []
        self.ln_weights = nn.ParameterList(nn.Parameter(th.ones(n_critics, 1, h)) for h in hidden)
        self.ln_biases = nn.ParameterList(nn.Parameter(th.zeros(n_critics, 1, h)) for h in hidden)

    def q_all(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Q of every member, stacked: `(n_critics, batch, 1)`."""
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        x = th.cat([features, actions], dim=1)
        h = x.unsqueeze(0).expand(self.n_critics, *x.shape)
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = th.baddbmm(bias, h, weight)
            if i == last:
                break
            if self.layer_norm:
                h = F.layer_norm(h, h.shape[-1:]) * self.ln_weights[i] + self.ln_biases[i]
            h = self.activation(h)
        return h

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """SB3's critic interface: one `(B, 1)` tensor per member."""
        return tuple(self.q_all(obs, actions).unbind(0))

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """The first member only (SB3's TD3-style interface)."""
        return self.q_all(obs, actions)[0]

    def member(self, index: int) -> nn.Sequential:
        """Member `index` as a plain `nn.Sequential` (Linear[, LayerNorm], activation, ...):
        a copy, for tests and inspection; it ignores the features extractor (flat Box obs)."""
        layers: list[nn.Module] = []
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            linear = nn.Linear(weight.shape[1], weight.shape[2])
            linear.weight.data.copy_(weight[index].T)
            linear.bias.data.copy_(bias[index, 0])
            layers.append(linear)
            if i == last:
                break
            if self.layer_norm:
                norm = nn.LayerNorm(weight.shape[2])
                norm.weight.data.copy_(self.ln_weights[i][index, 0])
                norm.bias.data.copy_(self.ln_biases[i][index, 0])
                layers.append(norm)
            layers.append(type(self.activation)())
        return nn.Sequential(*layers)
