"""Sampling-time execution of one or more action DiTs of one architecture as a single batched network.

A composition ``eps = sum_i w_i eps_i`` (Eq. 14, nested per Eq. 9) of k DiTs, run network after network,
launches k times the kernels of one DiT at every denoising step. At batch 1, which is what a robot
runs, a step costs what its kernel launches cost, not its arithmetic, so composed sampling would be
about k times slower than one DiT. Here the per-step weights of the k networks are stacked along a
leading axis and every layer of all k networks runs as one batched matmul, attention or layer norm:
a step of the composition costs about one DiT's step. With k = 1 it is the same computation as
:class:`~lerobot_codig.networks.dit.ActionDiT.forward` in fewer, larger kernels.

The stacked weights are copies, made for sampling only (no gradients, dropout off); the policy
rebuilds them whenever a source parameter changes (see ``CoDiGPolicyBase._sampling_denoiser``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from lerobot_codig.networks.denoiser import ConditionalDenoiser
from lerobot_codig.networks.dit import ActionDiT


def dit_architecture(dit: ActionDiT) -> tuple:
    """Everything that must agree for DiTs to be stacked (the observation projection need not: it runs
    once per chunk, in ``encode``)."""
    block = dit.blocks[0] if len(dit.blocks) else None
    return (
        dit.action_dim,
        dit.horizon,
        dit.action_embedding.out_features,
        len(dit.blocks),
        block.attention.num_heads if block is not None else None,
        block.mlp[0].out_features if block is not None else None,
        dit.timestep_embedding.frequency_dim,
    )


def can_stack(dits: Sequence[ActionDiT]) -> bool:
    """Same architecture, and nothing the batched path does not reproduce (attention variants, dropout)."""
    if not dits or len({dit_architecture(dit) for dit in dits}) != 1:
        return False
    for dit in dits:
        for block in dit.blocks:
            attention = block.attention
            if (
                not attention._qkv_same_embed_dim
                or attention.in_proj_bias is None
                or attention.bias_k is not None
            ):
                return False
            if attention.dropout > 0 or block.mlp[2].p > 0:
                return False
    return True


def _linear(modules: Sequence[torch.nn.Linear]) -> tuple[Tensor, Tensor]:
    """(S, in, out) weights and (S, 1, out) biases: the layout batched matmuls run fastest with."""
    weight = torch.stack([module.weight.detach().t() for module in modules]).contiguous()
    bias = torch.stack([module.bias.detach() for module in modules]).unsqueeze(1).contiguous()
    return weight, bias


def _apply(x: Tensor, weight_bias: tuple[Tensor, Tensor]) -> Tensor:
    """x (S, N, in) -> (S, N, out)."""
    weight, bias = weight_bias
    return torch.baddbmm(bias, x, weight)


class StackedActionDiT:
    """``sum_i w_i * dits[i](x_t, t, c_i)`` with the DiTs' weights stacked (see the module docstring)."""

    def __init__(self, dits: Sequence[ActionDiT], scales: Sequence[float]):
        if not can_stack(dits):
            raise ValueError("StackedActionDiT needs DiTs of one architecture without dropout.")
        first = dits[0]
        self.count = len(dits)
        self.action_dim, self.horizon = first.action_dim, first.horizon
        self.hidden = first.action_embedding.out_features
        self.frequency_dim = first.timestep_embedding.frequency_dim
        with torch.no_grad():
            self.timestep_1 = _linear([dit.timestep_embedding.mlp[0] for dit in dits])
            self.timestep_2 = _linear([dit.timestep_embedding.mlp[2] for dit in dits])
            self.action = _linear([dit.action_embedding for dit in dits])
            self.position = torch.stack([dit.position_embedding.detach()[0] for dit in dits]).unsqueeze(1)
            self.blocks = []
            for index in range(len(first.blocks)):
                blocks = [dit.blocks[index] for dit in dits]
                attention = blocks[0].attention
                self.blocks.append(
                    {
                        "modulation": _linear([block.adaptive_modulation[1] for block in blocks]),
                        "qkv": (
                            torch.stack(
                                [block.attention.in_proj_weight.detach().t() for block in blocks]
                            ).contiguous(),
                            torch.stack(
                                [block.attention.in_proj_bias.detach() for block in blocks]
                            ).unsqueeze(1),
                        ),
                        "out": _linear([block.attention.out_proj for block in blocks]),
                        "mlp_in": _linear([block.mlp[0] for block in blocks]),
                        "mlp_out": _linear([block.mlp[3] for block in blocks]),
                        "heads": attention.num_heads,
                        "eps": (blocks[0].norm1.eps, blocks[0].norm2.eps),
                        "gelu": blocks[0].mlp[1].approximate,
                    }
                )
            self.final_modulation = _linear([dit.final_layer.adaptive_modulation[1] for dit in dits])
            self.final = _linear([dit.final_layer.linear for dit in dits])
            self.final_eps = first.final_layer.norm.eps
            reference = first.action_embedding.weight
            self.scales = torch.tensor(list(scales), dtype=reference.dtype, device=reference.device).view(
                -1, 1, 1, 1
            )

    def __call__(
        self, noisy_actions: Tensor, timesteps: Tensor, conditionings: Sequence[Tensor | None]
    ) -> Tensor:
        if noisy_actions.shape[1:] != (self.horizon, self.action_dim):
            raise ValueError(
                f"ActionDiT expects noisy actions of shape (batch, {self.horizon}, {self.action_dim}), "
                f"got {tuple(noisy_actions.shape)}."
            )
        stacks, (batch, tokens, action_dim), hidden = self.count, noisy_actions.shape, self.hidden
        half = self.frequency_dim // 2
        frequencies = torch.exp(
            -math.log(10000) * torch.arange(half, device=noisy_actions.device, dtype=torch.float32) / half
        )
        angles = timesteps.float()[:, None] * frequencies[None]
        sinusoid = torch.cat([torch.cos(angles), torch.sin(angles)], dim=-1).to(noisy_actions.dtype)
        conditioning = _apply(
            F.silu(_apply(sinusoid.expand(stacks, batch, -1), self.timestep_1)), self.timestep_2
        )
        observation = [c if c is not None else torch.zeros_like(conditioning[0]) for c in conditionings]
        conditioning = F.silu(
            conditioning + torch.stack(observation)
        )  # (S, B, H); every modulation uses SiLU(c)

        x = _apply(noisy_actions.reshape(1, batch * tokens, action_dim).expand(stacks, -1, -1), self.action)
        x = x.view(stacks, batch, tokens, hidden) + self.position
        for block in self.blocks:
            shift_msa, scale_msa, gate_msa, shift_mlp, scale_mlp, gate_mlp = (
                _apply(conditioning, block["modulation"]).unsqueeze(2).chunk(6, dim=-1)
            )
            heads = block["heads"]
            h = F.layer_norm(x, (hidden,), eps=block["eps"][0]) * (1 + scale_msa) + shift_msa
            qkv = _apply(h.view(stacks, batch * tokens, hidden), block["qkv"])
            q, k, v = qkv.view(stacks * batch, tokens, 3, heads, hidden // heads).permute(2, 0, 3, 1, 4)
            attended = (
                F.scaled_dot_product_attention(q, k, v)
                .transpose(1, 2)
                .reshape(stacks, batch * tokens, hidden)
            )
            x = x + gate_msa * _apply(attended, block["out"]).view(stacks, batch, tokens, hidden)
            h = F.layer_norm(x, (hidden,), eps=block["eps"][1]) * (1 + scale_mlp) + shift_mlp
            h = F.gelu(
                _apply(h.view(stacks, batch * tokens, hidden), block["mlp_in"]), approximate=block["gelu"]
            )
            x = x + gate_mlp * _apply(h, block["mlp_out"]).view(stacks, batch, tokens, hidden)
        shift, scale = _apply(conditioning, self.final_modulation).unsqueeze(2).chunk(2, dim=-1)
        x = F.layer_norm(x, (hidden,), eps=self.final_eps) * (1 + scale) + shift
        noise = _apply(x.view(stacks, batch * tokens, hidden), self.final).view(
            stacks, batch, tokens, action_dim
        )
        return (noise * self.scales).sum(dim=0)


class StackedDenoiser:
    """A composition ``sum_i w_i eps_i`` of :class:`ConditionalDenoiser` terms as one denoiser (the
    interface of :mod:`lerobot_codig.composition`): ``encode`` runs every term's observation encoder and
    observation projection once per chunk, ``predict_noise`` the stacked DiTs once per step."""

    def __init__(self, terms: Sequence[tuple[ConditionalDenoiser, float]]):
        self.terms = list(terms)
        self.dit = StackedActionDiT(
            [denoiser.dit for denoiser, _ in self.terms], [scale for _, scale in self.terms]
        )

    def encode(self, observations: dict[str, Tensor]) -> list[Tensor | None]:
        return [denoiser.encode(observations) for denoiser, _ in self.terms]

    def predict_noise(
        self, noisy_actions: Tensor, timesteps: Tensor, encoding: list[Tensor | None]
    ) -> Tensor:
        return self.dit(noisy_actions, timesteps, encoding)
