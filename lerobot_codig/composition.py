"""The CoDiG mathematics, in pure torch (no LeRobot import), to be read next to the paper.

Notation follows the paper: ``x`` is an action chunk, ``y^r`` proprioception, ``y^c`` camera
images, ``eps_theta`` the frozen motion model (the prior), ``eps_phi`` the guidance model.

A *denoiser* is anything with two methods:

- ``encode(observations) -> encoding``: everything that depends on the observations only, done
  once per action chunk (vision encoders, state projection), not once per denoising step;
- ``predict_noise(noisy_actions, timesteps, encoding) -> eps``: the noise prediction.

:class:`ComposedDenoiser` is itself a denoiser, so compositions nest (Eq. 9): the prior of a
guidance model may be another composition, and a modality ``k + 1`` is stacked on ``1..k``
without retraining them.
"""

from __future__ import annotations

from typing import Any, Protocol

import torch
from torch import Tensor, nn


class Denoiser(Protocol):
    def encode(self, observations: dict[str, Tensor]) -> Any: ...

    def predict_noise(self, noisy_actions: Tensor, timesteps: Tensor, encoding: Any) -> Tensor: ...


class ComposedDenoiser(nn.Module):
    """Eq. 14 (and Eq. 9 when nested): ``eps = eps_theta(x_t, y^{1:k}, t) + w * eps_phi(x_t, y^{1:k+1}, t)``.

    ``guidance_scale`` ``w`` is 1 in the paper (Bayes' rule, Eq. 9); other values are exposed for
    study only. An ``nn.Module`` so that the prior's and the guidance's weights live in one state
    dict (``prior.*``, ``guidance.*``) when they are modules.
    """

    def __init__(self, prior: Denoiser, guidance: Denoiser, guidance_scale: float = 1.0):
        super().__init__()
        self.prior = prior
        self.guidance = guidance
        self.guidance_scale = guidance_scale

    def encode(self, observations: dict[str, Tensor]) -> tuple[Any, Any]:
        return self.prior.encode(observations), self.guidance.encode(observations)

    def predict_noise(self, noisy_actions: Tensor, timesteps: Tensor, encoding: tuple[Any, Any]) -> Tensor:
        prior_encoding, guidance_encoding = encoding
        prior_noise = self.prior.predict_noise(noisy_actions, timesteps, prior_encoding)
        guidance_noise = self.guidance.predict_noise(noisy_actions, timesteps, guidance_encoding)
        return prior_noise + self.guidance_scale * guidance_noise


def composition_terms(denoiser: Denoiser, scale: float = 1.0) -> list[tuple[Denoiser, float]]:
    """Eq. 9 unrolled: a (possibly nested) composition as the terms ``(eps_i, w_i)`` of ``sum_i w_i eps_i``.

    ``ComposedDenoiser(ComposedDenoiser(m, g1, w1), g2, w2)`` gives ``[(m, 1), (g1, w1), (g2, w2)]``; a
    plain denoiser gives itself with weight 1. Composition is linear in the noise predictions, so
    evaluating the terms together (``networks/stacked.py``) is the same composition.
    """
    if isinstance(denoiser, ComposedDenoiser):
        return composition_terms(denoiser.prior, scale) + composition_terms(
            denoiser.guidance, scale * denoiser.guidance_scale
        )
    return [(denoiser, scale)]


def require_epsilon_prediction(scheduler: Any, owner: str = "noise scheduler") -> None:
    """Scores compose by addition only for epsilon prediction (Eq. 2: eps is proportional to the score)."""
    prediction_type = scheduler.config.prediction_type
    if prediction_type != "epsilon":
        raise ValueError(
            f"{owner}: prediction_type={prediction_type!r}, but CoDiG composes noise predictions "
            "(Eq. 14), which is only defined for prediction_type='epsilon'. Set prediction_type='epsilon'."
        )


def masked_mse(prediction: Tensor, target: Tensor, action_is_pad: Tensor | None = None) -> Tensor:
    """Mean squared error over (batch, horizon, action_dim), ignoring padded chunk steps.

    Padding steps (past the episode's end) are zeroed exactly as LeRobot's diffusion loss does.
    """
    loss = torch.nn.functional.mse_loss(prediction, target, reduction="none")
    if action_is_pad is not None:
        loss = loss * (~action_is_pad).unsqueeze(-1).to(loss.dtype)
    return loss.mean()


def perturb_observations(
    observations: dict[str, Tensor], tau: float, generator: torch.Generator | None = None
) -> dict[str, Tensor]:
    """The observation kernel N(y~; y, tau^2 I) of Eq. 10-12 and 16, applied to every float input.

    tau must be small enough that p_tau(y~) ~ p(y); tau = 0 returns the observations unchanged.
    """
    if tau < 0:
        raise ValueError(f"observation_noise_std (tau) must be >= 0, got {tau}.")
    if tau == 0:
        return observations
    perturbed = {}
    for key, value in observations.items():
        if torch.is_floating_point(value):
            noise = torch.randn(value.shape, generator=generator, device=value.device, dtype=value.dtype)
            perturbed[key] = value + tau * noise
        else:
            perturbed[key] = value
    return perturbed


def forward_diffuse(
    scheduler: Any, actions: Tensor, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Sample t ~ U{0..T-1}, eps_0 ~ N(0, I) and x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps_0."""
    noise = torch.randn(actions.shape, generator=generator, device=actions.device, dtype=actions.dtype)
    timesteps = torch.randint(
        0,
        scheduler.config.num_train_timesteps,
        (actions.shape[0],),
        generator=generator,
        device=actions.device,
    ).long()
    return scheduler.add_noise(actions, noise, timesteps), noise, timesteps


def denoising_loss(
    model: Denoiser,
    scheduler: Any,
    actions: Tensor,
    observations: dict[str, Tensor],
    action_is_pad: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Eq. 7 (all observations) and Eq. 15 (proprioception only): || eps_0 - eps_theta(x_t, y, t) ||^2."""
    noisy_actions, noise, timesteps = forward_diffuse(scheduler, actions, generator)
    predicted = model.predict_noise(noisy_actions, timesteps, model.encode(observations))
    return masked_mse(predicted, noise, action_is_pad)


def residual_guidance_loss(
    prior: Denoiser,
    guidance: Denoiser,
    scheduler: Any,
    actions: Tensor,
    observations: dict[str, Tensor],
    observation_noise_std: float = 0.0,
    action_is_pad: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Eq. 16: || eps_0 - eps_phi(y~^c, x_t, y~^r, t) - eps_theta(x_t, y~^r, t) ||^2.

    The frozen prior is evaluated under ``torch.no_grad`` on the same x_t, t and eps_0 as the
    guidance model, and both see the same perturbed observations y~. The constant 1/2 of Eq. 16 is
    dropped, as in Eq. 15, so both stages report losses on one scale (Adam is invariant to it).
    """
    noisy_actions, noise, timesteps = forward_diffuse(scheduler, actions, generator)
    observations = perturb_observations(observations, observation_noise_std, generator)
    with torch.no_grad():
        prior_noise = prior.predict_noise(noisy_actions, timesteps, prior.encode(observations))
    guidance_noise = guidance.predict_noise(noisy_actions, timesteps, guidance.encode(observations))
    return masked_mse(guidance_noise + prior_noise, noise, action_is_pad)


def sample_actions(
    denoiser: Denoiser,
    scheduler: Any,
    observations: dict[str, Tensor],
    action_shape: tuple[int, ...],
    num_inference_steps: int,
    generator: torch.Generator | None = None,
    initial_noise: Tensor | None = None,
) -> Tensor:
    """Ancestral sampling, Eq. 13, with the (possibly composed) noise prediction of Eq. 14.

    The observations are encoded once per chunk; each denoising step only runs the action
    networks. ``initial_noise`` is x_T (drawn from N(0, I) when not given). The reverse kernel
    itself is the scheduler's ``step`` (diffusers' DDPMScheduler for Eq. 13, or DDIMScheduler for
    fewer steps).
    """
    require_epsilon_prediction(scheduler)
    reference = next(iter(observations.values()))
    encoding = denoiser.encode(observations)
    if initial_noise is None:
        initial_noise = torch.randn(action_shape, generator=generator, device=reference.device)
    sample = initial_noise.to(device=reference.device, dtype=torch.float32) * scheduler.init_noise_sigma
    scheduler.set_timesteps(num_inference_steps, device=reference.device)
    for timestep in scheduler.timesteps:
        timesteps = torch.full((action_shape[0],), int(timestep), device=reference.device, dtype=torch.long)
        noise = denoiser.predict_noise(sample, timesteps, encoding)
        sample = scheduler.step(noise, timestep, sample, generator=generator).prev_sample
    return sample
