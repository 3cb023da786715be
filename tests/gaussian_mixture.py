"""A 2-D mixture of Gaussians with known scores, to test the CoDiG mathematics exactly.

Four clusters at (+-2, +-2). The "action" x is a point (shape (batch, 1, 2), i.e. horizon 1); the
observation modalities are cluster labels: ``side_x`` (left/right) and ``side_y`` (bottom/top).
Under the DDPM forward process every marginal is again a Gaussian mixture, so the prior score
and every conditional score are known in closed form.
"""

from __future__ import annotations

import torch
from diffusers import DDPMScheduler
from torch import Tensor, nn

CENTRES = torch.tensor([[-2.0, -2.0], [-2.0, 2.0], [2.0, -2.0], [2.0, 2.0]])
CLUSTER_STD = 0.3


def make_scheduler() -> DDPMScheduler:
    return DDPMScheduler(
        num_train_timesteps=100,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=False,
        variance_type="fixed_large",
        prediction_type="epsilon",
    )


def cluster_mask(side_x: Tensor | None = None, side_y: Tensor | None = None) -> Tensor:
    """(batch, 4) boolean: which clusters agree with the given labels (1 = positive side)."""
    batch = (side_x if side_x is not None else side_y).shape[0]
    mask = torch.ones(batch, len(CENTRES), dtype=torch.bool)
    if side_x is not None:
        mask &= (CENTRES[:, 0] > 0)[None] == side_x.bool()[:, None]
    if side_y is not None:
        mask &= (CENTRES[:, 1] > 0)[None] == side_y.bool()[:, None]
    return mask


def analytic_noise(scheduler: DDPMScheduler, x_t: Tensor, timesteps: Tensor, mask: Tensor | None) -> Tensor:
    """eps*(x_t, t) = -sqrt(1 - abar_t) grad log q_t(x_t | clusters in mask), exactly."""
    alpha_bar = scheduler.alphas_cumprod[timesteps].to(x_t.dtype)[:, None]  # (batch, 1)
    point = x_t[:, 0]  # (batch, 2)
    means = alpha_bar.sqrt()[:, None] * CENTRES[None]  # (batch, 4, 2)
    variance = alpha_bar * CLUSTER_STD**2 + (1 - alpha_bar)  # (batch, 1)
    log_weights = -((point[:, None] - means) ** 2).sum(-1) / (2 * variance)
    if mask is not None:
        log_weights = log_weights.masked_fill(~mask, float("-inf"))
    responsibilities = torch.softmax(log_weights, dim=-1)
    score = (responsibilities[..., None] * (means - point[:, None])).sum(1) / variance
    return (-(1 - alpha_bar).sqrt() * score)[:, None]


def sample_data(count: int, generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
    cluster = torch.randint(0, len(CENTRES), (count,), generator=generator)
    points = CENTRES[cluster] + CLUSTER_STD * torch.randn(count, 2, generator=generator)
    side_x = (CENTRES[cluster, 0] > 0).long()
    side_y = (CENTRES[cluster, 1] > 0).long()
    return points[:, None], side_x, side_y


def nearest_cluster(points: Tensor) -> Tensor:
    return torch.cdist(points[:, 0], CENTRES).argmin(dim=-1)


class AnalyticDenoiser:
    """The exact eps of the data (or of its restriction to the labelled clusters)."""

    def __init__(self, scheduler: DDPMScheduler, conditioned_on: tuple[str, ...] = ()):
        self.scheduler = scheduler
        self.conditioned_on = conditioned_on

    def encode(self, observations: dict[str, Tensor]) -> Tensor | None:
        labels = {key: observations[key] for key in self.conditioned_on}
        return cluster_mask(**labels) if labels else None

    def predict_noise(self, noisy_actions: Tensor, timesteps: Tensor, encoding: Tensor | None) -> Tensor:
        return analytic_noise(self.scheduler, noisy_actions, timesteps, encoding)


class LabelGuidanceNet(nn.Module):
    """A small MLP eps_phi(x_t, label, t) for one binary label modality."""

    def __init__(self, label_key: str, hidden: int = 128, num_train_timesteps: int = 100):
        super().__init__()
        self.label_key = label_key
        self.num_train_timesteps = num_train_timesteps
        self.net = nn.Sequential(
            nn.Linear(2 + 2 + 16, hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, 2),
        )

    def encode(self, observations: dict[str, Tensor]) -> Tensor:
        return nn.functional.one_hot(observations[self.label_key].long(), 2).float()

    def predict_noise(self, noisy_actions: Tensor, timesteps: Tensor, encoding: Tensor) -> Tensor:
        frequencies = torch.arange(1, 9, dtype=torch.float32)
        phase = timesteps.float()[:, None] / self.num_train_timesteps * frequencies[None] * torch.pi
        time_features = torch.cat([phase.sin(), phase.cos()], dim=-1)
        inputs = torch.cat([noisy_actions[:, 0], encoding, time_features], dim=-1)
        return self.net(inputs)[:, None]
