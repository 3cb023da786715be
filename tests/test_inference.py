"""Sampling does once per chunk what can be done once, and its batched (stacked) execution of the
composed DiTs gives the same actions as evaluating the networks one by one."""

from __future__ import annotations

import pytest
import torch

from lerobot_codig.composition import ComposedDenoiser, composition_terms
from lerobot_codig.networks.denoiser import ConditionalDenoiser
from lerobot_codig.networks.observation_encoder import ObservationEncoder
from lerobot_codig.networks.stacked import StackedActionDiT, StackedDenoiser, can_stack
from lerobot_policy_codig import CoDiGDiTConfig, CoDiGMotionConfig
from lerobot_policy_codig.common.modeling_common import build_denoiser
from tests.lerobot_helpers import build, load_for_policy, save_checkpoint, train_steps, write_dataset
from tests.test_policies import SMALL, chunk, guidance_config, sample_batch


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("inference_data")
    write_dataset(root / "motion", episodes=3, seed=0)
    write_dataset(root / "visual", episodes=2, camera=True, action_offset=0.3, seed=1)
    return root


@pytest.fixture(scope="module")
def policies(data, tmp_path_factory):
    """Trained (so that no network predicts zero) motion, dit, CoDiG and a CoDiG stacked on CoDiG (Eq. 9)."""
    out = tmp_path_factory.mktemp("inference_ckpt")
    found = {}

    def train(name, config, dataset_name):
        dataset = load_for_policy(data / dataset_name, config)
        policy, pre, post = build(config, dataset)
        train_steps(policy, pre, dataset, steps=6)
        found[name] = {
            "policy": policy.eval(),
            "preprocessor": pre,
            "dataset": dataset,
            "folder": save_checkpoint(policy, pre, post, out / name),
        }

    train("codig_motion", CoDiGMotionConfig(**SMALL), "motion")
    train("codig_dit", CoDiGDiTConfig(**SMALL), "visual")
    train("codig_guidance", guidance_config(found["codig_motion"]["folder"], guidance_scale=0.7), "visual")
    train("nested", guidance_config(found["codig_guidance"]["folder"]), "visual")
    return found


def network_by_network(policy, batch) -> torch.Tensor:
    """The same chunk with the composition evaluated module by module (ComposedDenoiser.predict_noise)."""
    original = policy._sampling_denoiser
    policy._sampling_denoiser = lambda: policy.model
    try:
        return chunk(policy, batch)
    finally:
        policy._sampling_denoiser = original


@pytest.mark.parametrize("name", ["codig_motion", "codig_dit", "codig_guidance", "nested"])
@pytest.mark.parametrize("sampler", [("DDPM", 8), ("DDIM", 4)])
def test_stacked_sampling_equals_network_by_network(policies, name, sampler, monkeypatch):
    entry = policies[name]
    policy = entry["policy"]
    monkeypatch.setattr(policy.config, "noise_scheduler_type", sampler[0])
    monkeypatch.setattr(policy.config, "num_inference_steps", sampler[1])
    from lerobot_policy_codig.common.modeling_common import make_noise_scheduler

    monkeypatch.setattr(policy, "noise_scheduler", make_noise_scheduler(policy.config))
    batch = sample_batch(entry["dataset"], entry["preprocessor"])
    assert isinstance(policy._sampling_denoiser(), StackedDenoiser)
    expected = network_by_network(policy, batch)
    assert expected.abs().max() > 0
    torch.testing.assert_close(chunk(policy, batch), expected, rtol=1e-5, atol=1e-5)


def test_nested_composition_unrolls_to_weighted_terms(policies):
    model = policies["nested"]["policy"].model
    terms = composition_terms(model)
    assert [scale for _, scale in terms] == [1.0, 0.7, 1.0]  # motion, first guidance (w=0.7), second guidance
    assert (
        terms[0][0] is model.prior.prior
        and terms[1][0] is model.prior.guidance
        and terms[2][0] is model.guidance
    )
    assert composition_terms(model.guidance) == [(model.guidance, 1.0)]


def test_observations_are_encoded_once_per_chunk_and_the_dits_run_once_per_step(policies, monkeypatch):
    policy, entry = policies["nested"]["policy"], policies["nested"]
    encoder_calls, stacked_calls = [], []
    hooks = [
        module.register_forward_hook(lambda *_: encoder_calls.append(1))
        for module in policy.modules()
        if isinstance(module, ObservationEncoder)
    ]
    original = StackedActionDiT.__call__
    monkeypatch.setattr(
        StackedActionDiT, "__call__", lambda self, *a: stacked_calls.append(1) or original(self, *a)
    )
    try:
        chunk(policy, sample_batch(entry["dataset"], entry["preprocessor"]))
    finally:
        for hook in hooks:
            hook.remove()
    assert len(hooks) == 3 and len(encoder_calls) == 3  # one encoder per network, once each
    assert len(stacked_calls) == policy.num_inference_steps  # all three DiTs in one call per step


def test_stacked_weights_follow_training_and_are_dropped_by_train(policies):
    entry = policies["codig_dit"]
    policy, batch = entry["policy"], sample_batch(entry["dataset"], entry["preprocessor"])
    before = chunk(policy, batch)
    stacked = policy._sampling_denoiser()
    assert policy._sampling_denoiser() is stacked  # cached while the weights do not change
    train_steps(policy, entry["preprocessor"], entry["dataset"], steps=1)  # train(), one update
    assert policy._stacked_sampler is None
    policy.eval()
    after = chunk(policy, batch)
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, network_by_network(policy, batch), rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        next(policy.model.dit.parameters()).add_(0.1)  # an in-place change is seen too
    assert policy._sampling_denoiser() is not stacked
    torch.testing.assert_close(chunk(policy, batch), network_by_network(policy, batch), rtol=1e-5, atol=1e-5)


def test_dits_of_different_sizes_are_not_stacked(policies):
    config = CoDiGDiTConfig(**{**SMALL, "dit_hidden_dim": 48})
    config.input_features = policies["codig_dit"]["policy"].config.input_features
    config.output_features = policies["codig_dit"]["policy"].config.output_features
    other = build_denoiser(config)
    model = ComposedDenoiser(policies["codig_dit"]["policy"].model, other)
    assert isinstance(other, ConditionalDenoiser)
    assert not can_stack([denoiser.dit for denoiser, _ in composition_terms(model)])
