"""The CoDiG mathematics on a problem with a known answer (tests/gaussian_mixture.py).

The prior is the exact score of a 4-cluster mixture; guidance models are *learned* with the
residual loss of Eq. 16 from labelled samples. Composition (Eq. 14) must then reproduce the
analytic conditional score, and ancestral sampling (Eq. 13) the conditional distribution.
"""

from __future__ import annotations

import pytest
import torch
from diffusers import DDPMScheduler

from lerobot_codig.composition import (
    ComposedDenoiser,
    masked_mse,
    perturb_observations,
    require_epsilon_prediction,
    residual_guidance_loss,
    sample_actions,
)
from tests.gaussian_mixture import (
    AnalyticDenoiser,
    LabelGuidanceNet,
    analytic_noise,
    cluster_mask,
    make_scheduler,
    nearest_cluster,
    sample_data,
)

TRAIN_STEPS = 1500
# Relative squared error of the composed eps against the analytic conditional eps, averaged over
# noisy samples of the conditional distribution at all timesteps. The label-free prior is off by
# about 0.12 on this measure and a trained composition by about 0.002, so 0.02 is a tight bound
# that a model ignoring the label cannot meet.
SCORE_TOLERANCE = 0.02


def train_guidance(prior, label_key: str, scheduler: DDPMScheduler, seed: int) -> LabelGuidanceNet:
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    guidance = LabelGuidanceNet(label_key)
    optimizer = torch.optim.Adam(guidance.parameters(), lr=2e-3)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, TRAIN_STEPS)
    for _ in range(TRAIN_STEPS):
        points, side_x, side_y = sample_data(512, generator)
        loss = residual_guidance_loss(
            prior, guidance, scheduler, points, {"side_x": side_x, "side_y": side_y}, generator=generator
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
    return guidance.eval()


@pytest.fixture(scope="module")
def scheduler() -> DDPMScheduler:
    return make_scheduler()


@pytest.fixture(scope="module")
def prior(scheduler):
    return AnalyticDenoiser(scheduler)


@pytest.fixture(scope="module")
def guidance_x(prior, scheduler):
    return train_guidance(prior, "side_x", scheduler, seed=0)


@pytest.fixture(scope="module")
def guidance_xy(prior, guidance_x, scheduler):
    # Eq. 9: the second modality is learned relative to the composed (prior + side_x) model.
    return train_guidance(ComposedDenoiser(prior, guidance_x), "side_y", scheduler, seed=1)


def relative_score_error(model, target, scheduler, labels: dict, seed: int) -> float:
    generator = torch.Generator().manual_seed(seed)
    points, side_x, side_y = sample_data(20000, generator)
    keep = cluster_mask(**{key: torch.full_like(side_x, value) for key, value in labels.items()})
    keep = keep[torch.arange(len(points)), nearest_cluster(points)]
    points = points[keep]
    observations = {key: torch.full((len(points),), value) for key, value in labels.items()}
    timesteps = torch.randint(0, 100, (len(points),), generator=generator)
    noise = torch.randn(points.shape, generator=generator)
    noisy = scheduler.add_noise(points, noise, timesteps)
    with torch.no_grad():
        predicted = model.predict_noise(noisy, timesteps, model.encode(observations))
        expected = target.predict_noise(noisy, timesteps, target.encode(observations))
    return float(((predicted - expected) ** 2).sum() / (expected**2).sum())


def draw(model, scheduler, labels: dict, count: int = 2000, seed: int = 0) -> torch.Tensor:
    observations = {key: torch.full((count,), value) for key, value in labels.items()} or {
        "side_x": torch.zeros(count, dtype=torch.long)
    }
    with torch.no_grad():
        samples = sample_actions(
            model, scheduler, observations, (count, 1, 2), 100, generator=torch.Generator().manual_seed(seed)
        )
    return torch.bincount(nearest_cluster(samples), minlength=4).float() / count


def test_prior_alone_spreads_over_all_clusters(prior, scheduler):
    fractions = draw(prior, scheduler, {})
    assert torch.all((fractions > 0.18) & (fractions < 0.32)), fractions


@pytest.mark.parametrize("side", [0, 1])
def test_composed_score_matches_analytic_conditional_score(prior, guidance_x, scheduler, side):
    composed = ComposedDenoiser(prior, guidance_x)
    target = AnalyticDenoiser(scheduler, conditioned_on=("side_x",))
    error = relative_score_error(composed, target, scheduler, {"side_x": side}, seed=10 + side)
    prior_error = relative_score_error(prior, target, scheduler, {"side_x": side}, seed=10 + side)
    assert error < SCORE_TOLERANCE, error
    assert prior_error > 4 * SCORE_TOLERANCE, prior_error  # the test can tell a wrong model apart


@pytest.mark.parametrize("side", [0, 1])
def test_composed_samples_land_in_conditioned_clusters(prior, guidance_x, scheduler, side):
    fractions = draw(ComposedDenoiser(prior, guidance_x), scheduler, {"side_x": side}, seed=side)
    on_side = cluster_mask(side_x=torch.tensor([side]))[0]
    assert fractions[on_side].sum() >= 0.9, fractions
    assert torch.all(fractions[on_side] > 0.3), fractions  # both clusters of that side stay covered


@pytest.mark.parametrize(("side_x", "side_y"), [(0, 1), (1, 0)])
def test_nested_composition_of_two_modalities(prior, guidance_x, guidance_xy, scheduler, side_x, side_y):
    model = ComposedDenoiser(ComposedDenoiser(prior, guidance_x), guidance_xy)
    labels = {"side_x": side_x, "side_y": side_y}
    target = AnalyticDenoiser(scheduler, conditioned_on=("side_x", "side_y"))
    assert relative_score_error(model, target, scheduler, labels, seed=20) < 2 * SCORE_TOLERANCE
    fractions = draw(model, scheduler, labels, seed=3)
    cluster = int(torch.nonzero(cluster_mask(torch.tensor([side_x]), torch.tensor([side_y]))[0])[0])
    assert fractions[cluster] >= 0.9, fractions


def test_guidance_scale_scales_only_the_guidance_term(prior, guidance_x, scheduler):
    noisy = torch.randn(8, 1, 2)
    timesteps = torch.full((8,), 50)
    observations = {"side_x": torch.ones(8, dtype=torch.long)}
    eps_prior = prior.predict_noise(noisy, timesteps, prior.encode(observations))
    eps_guidance = guidance_x.predict_noise(noisy, timesteps, guidance_x.encode(observations))
    for scale in (0.0, 1.0, 2.5):
        model = ComposedDenoiser(prior, guidance_x, guidance_scale=scale)
        composed = model.predict_noise(noisy, timesteps, model.encode(observations))
        torch.testing.assert_close(composed, eps_prior + scale * eps_guidance)


def test_residual_loss_is_zero_at_the_exact_residual(scheduler):
    """Eq. 16 with eps_phi = eps* - eps_theta and the same (x_t, t, eps_0): only the DSM noise remains,
    and its expectation equals that of the conditional model's own loss (Eq. 7)."""
    prior = AnalyticDenoiser(scheduler)
    conditional = AnalyticDenoiser(scheduler, conditioned_on=("side_x",))

    class ExactResidual:
        def encode(self, observations):
            return conditional.encode(observations)

        def predict_noise(self, noisy, timesteps, encoding):
            return analytic_noise(scheduler, noisy, timesteps, encoding) - analytic_noise(
                scheduler, noisy, timesteps, None
            )

    points, side_x, side_y = sample_data(4096, torch.Generator().manual_seed(0))
    observations = {"side_x": side_x}
    residual = residual_guidance_loss(
        prior, ExactResidual(), scheduler, points, observations, generator=torch.Generator().manual_seed(5)
    )
    from lerobot_codig.composition import denoising_loss

    direct = denoising_loss(
        conditional, scheduler, points, observations, generator=torch.Generator().manual_seed(5)
    )
    torch.testing.assert_close(residual, direct)


def test_prior_gets_no_gradient_in_the_residual_loss(scheduler):
    prior_net, guidance_net = LabelGuidanceNet("side_x"), LabelGuidanceNet("side_x")
    points, side_x, _ = sample_data(64, torch.Generator().manual_seed(0))
    loss = residual_guidance_loss(prior_net, guidance_net, scheduler, points, {"side_x": side_x})
    loss.backward()
    assert all(parameter.grad is None for parameter in prior_net.parameters())
    assert all(parameter.grad is not None for parameter in guidance_net.parameters())


def test_padding_is_masked_like_lerobot_diffusion():
    prediction, target = torch.zeros(2, 3, 1), torch.ones(2, 3, 1)
    is_pad = torch.tensor([[False, False, True], [False, True, True]])
    assert masked_mse(prediction, target, is_pad).item() == pytest.approx(3 / 6)
    assert masked_mse(prediction, target).item() == pytest.approx(1.0)


def test_observation_noise_kernel():
    observations = {"state": torch.zeros(20000, 3), "label": torch.ones(20000, dtype=torch.long)}
    assert perturb_observations(observations, 0.0) is observations
    noisy = perturb_observations(observations, 0.1, torch.Generator().manual_seed(0))
    assert noisy["state"].std().item() == pytest.approx(0.1, rel=0.03)
    assert torch.equal(noisy["label"], observations["label"])  # labels/integers are not noised
    with pytest.raises(ValueError, match="tau"):
        perturb_observations(observations, -1.0)


def test_non_epsilon_prediction_is_rejected():
    scheduler = DDPMScheduler(num_train_timesteps=10, prediction_type="sample")
    with pytest.raises(ValueError, match="prediction_type='sample'.*epsilon"):
        require_epsilon_prediction(scheduler)
    with pytest.raises(ValueError, match="epsilon"):
        sample_actions(AnalyticDenoiser(make_scheduler()), scheduler, {"x": torch.zeros(2)}, (2, 1, 2), 10)
