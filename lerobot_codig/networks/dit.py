"""A Diffusion Transformer over the action chunk (Peebles & Xie 2023, adaLN-Zero blocks).

Each action step of the chunk is a token. The diffusion timestep and the observation encoding
are summed into one conditioning vector (DiT's "timestep + class" embedding) that modulates
every block through adaptive layer norm. All modulations and the output projection start at
zero, so a freshly built network predicts exactly zero noise: a fresh guidance model leaves its
prior's samples unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn


@dataclass(frozen=True)
class DiTSize:
    hidden_dim: int
    depth: int
    num_heads: int


# `small` and `base` are DiT-S and DiT-B of Peebles & Xie. The paper's "DiT-small (~90M)" and
# "DiT-base (~190M)" are these transformers plus five ResNet-18 camera encoders (5 x 11M).
DIT_PRESETS: dict[str, DiTSize] = {
    "tiny": DiTSize(hidden_dim=128, depth=4, num_heads=4),
    "small": DiTSize(hidden_dim=384, depth=12, num_heads=6),
    "base": DiTSize(hidden_dim=768, depth=12, num_heads=12),
}


def modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class TimestepEmbedder(nn.Module):
    """Sinusoidal embedding of the integer diffusion step followed by an MLP (as in DiT)."""

    def __init__(self, hidden_dim: int, frequency_dim: int = 256):
        super().__init__()
        self.frequency_dim = frequency_dim
        self.mlp = nn.Sequential(
            nn.Linear(frequency_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, hidden_dim)
        )

    def forward(self, timesteps: Tensor) -> Tensor:
        half = self.frequency_dim // 2
        frequencies = torch.exp(
            -math.log(10000) * torch.arange(half, device=timesteps.device, dtype=torch.float32) / half
        )
        angles = timesteps.float()[:, None] * frequencies[None]
        return self.mlp(torch.cat([torch.cos(angles), torch.sin(angles)], dim=-1))


class DiTBlock(nn.Module):
    def __init__(self, hidden_dim: int, num_heads: int, mlp_ratio: float, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        self.attention = nn.MultiheadAttention(hidden_dim, num_heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        mlp_dim = int(hidden_dim * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(hidden_dim, mlp_dim),
            nn.GELU(approximate="tanh"),
            nn.Dropout(dropout),
            nn.Linear(mlp_dim, hidden_dim),
        )
        self.adaptive_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, 6 * hidden_dim))

    def forward(self, x: Tensor, conditioning: Tensor) -> Tensor:
        shift_msa, scale_msa, gate_msa, shift_mlp, scale_mlp, gate_mlp = self.adaptive_modulation(
            conditioning
        ).chunk(6, dim=-1)
        h = modulate(self.norm1(x), shift_msa, scale_msa)
        x = x + gate_msa.unsqueeze(1) * self.attention(h, h, h, need_weights=False)[0]
        x = x + gate_mlp.unsqueeze(1) * self.mlp(modulate(self.norm2(x), shift_mlp, scale_mlp))
        return x


class FinalLayer(nn.Module):
    def __init__(self, hidden_dim: int, output_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        self.adaptive_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, 2 * hidden_dim))
        self.linear = nn.Linear(hidden_dim, output_dim)

    def forward(self, x: Tensor, conditioning: Tensor) -> Tensor:
        shift, scale = self.adaptive_modulation(conditioning).chunk(2, dim=-1)
        return self.linear(modulate(self.norm(x), shift, scale))


class ActionDiT(nn.Module):
    """eps(x_t, y, t) for an action chunk x_t of shape (batch, horizon, action_dim).

    ``conditioning_dim`` is the size of the observation encoding y (already one vector per
    sample); 0 builds an unconditional model.
    """

    def __init__(
        self,
        action_dim: int,
        horizon: int,
        conditioning_dim: int,
        size: DiTSize,
        mlp_ratio: float = 4.0,
        dropout: float = 0.0,
    ):
        super().__init__()
        self.action_dim = action_dim
        self.horizon = horizon
        hidden = size.hidden_dim
        self.action_embedding = nn.Linear(action_dim, hidden)
        self.position_embedding = nn.Parameter(torch.zeros(1, horizon, hidden))
        self.timestep_embedding = TimestepEmbedder(hidden)
        self.observation_projection = (
            nn.Sequential(nn.Linear(conditioning_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden))
            if conditioning_dim > 0
            else None
        )
        self.blocks = nn.ModuleList(
            [DiTBlock(hidden, size.num_heads, mlp_ratio, dropout) for _ in range(size.depth)]
        )
        self.final_layer = FinalLayer(hidden, action_dim)
        self._initialize_weights()

    def _initialize_weights(self) -> None:
        # DiT's initialisation: Xavier for linear layers, zero for every adaLN modulation and the
        # output projection (adaLN-Zero), so each block starts as the identity and eps starts at 0.
        for module in self.modules():
            if isinstance(module, nn.Linear):
                nn.init.xavier_uniform_(module.weight)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
        nn.init.normal_(self.position_embedding, std=0.02)
        for block in self.blocks:
            nn.init.zeros_(block.adaptive_modulation[-1].weight)
            nn.init.zeros_(block.adaptive_modulation[-1].bias)
        nn.init.zeros_(self.final_layer.adaptive_modulation[-1].weight)
        nn.init.zeros_(self.final_layer.adaptive_modulation[-1].bias)
        nn.init.zeros_(self.final_layer.linear.weight)
        nn.init.zeros_(self.final_layer.linear.bias)

    def project_observation(self, observation_encoding: Tensor | None) -> Tensor | None:
        """The observation part of the conditioning vector. It depends on the observations only, so a
        sampler computes it once per action chunk (in ``encode``), not once per denoising step."""
        if self.observation_projection is None:
            return None
        return self.observation_projection(observation_encoding)

    def forward(
        self, noisy_actions: Tensor, timesteps: Tensor, observation_conditioning: Tensor | None
    ) -> Tensor:
        """``observation_conditioning`` is :meth:`project_observation` of the observation encoding."""
        if noisy_actions.shape[1:] != (self.horizon, self.action_dim):
            raise ValueError(
                f"ActionDiT expects noisy actions of shape (batch, {self.horizon}, {self.action_dim}), "
                f"got {tuple(noisy_actions.shape)}."
            )
        conditioning = self.timestep_embedding(timesteps)
        if observation_conditioning is not None:
            conditioning = conditioning + observation_conditioning
        x = self.action_embedding(noisy_actions) + self.position_embedding
        for block in self.blocks:
            x = block(x, conditioning)
        return self.final_layer(x, conditioning)
