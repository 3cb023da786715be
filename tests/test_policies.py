"""The three policy types on real LeRobot datasets written by the tests, built through LeRobot's
own factories (make_policy, make_pre_post_processors) as lerobot-train builds them."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import huggingface_hub.constants
import pytest
import torch
from lerobot.policies.factory import make_pre_post_processors
from lerobot.processor import NormalizerProcessorStep
from safetensors.torch import load_file

from lerobot_policy_codig import CoDiGConfig, CoDiGDiTConfig, CoDiGMotionConfig
from lerobot_policy_codig.codig_dit.modeling_codig_dit import CoDiGDiTPolicy
from lerobot_policy_codig.codig_guidance.modeling_codig_guidance import CoDiGPolicy
from lerobot_policy_codig.codig_motion.modeling_codig_motion import CoDiGMotionPolicy
from tests.lerobot_helpers import (
    build,
    load_for_policy,
    save_checkpoint,
    train_steps,
    write_dataset,
    write_hub_cache,
)

# A very small network so that each test trains in a second or two on a CPU.
SMALL = {
    "device": "cpu",
    "horizon": 8,
    "n_action_steps": 4,
    "num_inference_steps": 8,
    "dit_hidden_dim": 32,
    "dit_depth": 2,
    "dit_num_heads": 2,
    "vision_channels": (8, 16),
    "image_feature_dim": 16,
    "image_size": (32, 32),
    "push_to_hub": False,
}


def normalizer_stats(preprocessor) -> dict[str, torch.Tensor]:
    step = next(step for step in preprocessor.steps if isinstance(step, NormalizerProcessorStep))
    return step.state_dict()


def fixed_noise(batch: int = 2) -> torch.Tensor:
    return torch.randn(batch, SMALL["horizon"], 4, generator=torch.Generator().manual_seed(7))


def chunk(policy, batch) -> torch.Tensor:
    """An action chunk with every random draw of the sampler fixed (x_T and the DDPM noise)."""
    torch.manual_seed(11)
    return policy.predict_action_chunk(batch, noise=fixed_noise(batch["observation.state"].shape[0]))


def sample_batch(dataset, preprocessor, count: int = 2) -> dict:
    batch = torch.utils.data.default_collate([dataset[i] for i in range(count)])
    return preprocessor(batch)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_dataset(root / "motion", episodes=4, seed=0)
    # Visual demos with shifted actions, so their statistics differ from the motion data's.
    write_dataset(root / "visual", episodes=2, camera=True, action_offset=0.3, seed=1)
    write_dataset(root / "visual_3d_action", episodes=1, camera=True, action_dim=3, seed=2)
    write_dataset(root / "visual_5d_state", episodes=1, camera=True, state_dim=5, seed=3)
    return root


@pytest.fixture(scope="module")
def prior_folder(data, tmp_path_factory) -> Path:
    config = CoDiGMotionConfig(**SMALL)
    dataset = load_for_policy(data / "motion", config)
    policy, preprocessor, postprocessor = build(config, dataset)
    train_steps(policy, preprocessor, dataset, steps=5)
    return save_checkpoint(
        policy, preprocessor, postprocessor, tmp_path_factory.mktemp("prior") / "pretrained_model"
    )


def guidance_config(prior: Path | str, **overrides) -> CoDiGConfig:
    return CoDiGConfig(**{**SMALL, "motion_prior_path": str(prior), **overrides})


@pytest.fixture(scope="module")
def trained_codig(data, prior_folder, tmp_path_factory):
    config = guidance_config(prior_folder)
    dataset = load_for_policy(data / "visual", config)
    policy, preprocessor, postprocessor = build(config, dataset)
    prior_before = {key: value.clone() for key, value in policy.model.prior.state_dict().items()}
    optimizer, losses = train_steps(policy, preprocessor, dataset, steps=8)
    folder = save_checkpoint(
        policy, preprocessor, postprocessor, tmp_path_factory.mktemp("codig") / "pretrained_model"
    )
    return {
        "policy": policy,
        "preprocessor": preprocessor,
        "dataset": dataset,
        "optimizer": optimizer,
        "prior_before": prior_before,
        "losses": losses,
        "folder": folder,
    }


# --- discovery ---------------------------------------------------------------------------------


def test_distribution_name_carries_lerobots_plugin_prefix():
    import importlib.metadata

    names = {dist.metadata["Name"] for dist in importlib.metadata.distributions()}
    assert "lerobot_policy_codig" in names


def test_plugin_discovery_exactly_as_lerobot_does_it():
    """In a fresh interpreter nothing is registered until register_third_party_plugins() runs."""
    script = """
from lerobot.configs import PreTrainedConfig
before = set(PreTrainedConfig.get_known_choices())
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
from lerobot.policies.factory import get_policy_class, make_policy_config, make_pre_post_processors
for name in ("codig_motion", "codig_guidance", "codig_dit"):
    assert name not in before, name
    cls = get_policy_class(name)
    config = make_policy_config(name, device="cpu")
    pre, post = make_pre_post_processors(config, dataset_stats={})
    print(name, cls.__name__, pre.steps[-1].__class__.__name__, post.steps[0].__class__.__name__)
"""
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True
    )
    lines = result.stdout.strip().splitlines()
    assert lines == [
        "codig_motion CoDiGMotionPolicy NormalizerProcessorStep UnnormalizerProcessorStep",
        "codig_guidance CoDiGPolicy NormalizerProcessorStep UnnormalizerProcessorStep",
        "codig_dit CoDiGDiTPolicy NormalizerProcessorStep UnnormalizerProcessorStep",
    ]


# --- codig_motion ------------------------------------------------------------------------------


def test_motion_model_ignores_every_feature_but_the_state(data):
    config = CoDiGMotionConfig(**SMALL)
    dataset = load_for_policy(data / "visual", config)
    policy, preprocessor, _ = build(config, dataset)
    assert list(policy.config.input_features) == ["observation.state"]
    normalizer = next(step for step in preprocessor.steps if isinstance(step, NormalizerProcessorStep))
    assert set(normalizer.features) == {"observation.state", "action"}
    batch = sample_batch(dataset, preprocessor)
    batch_without_image = {key: value for key, value in batch.items() if key != "observation.image"}
    policy.reset()
    torch.testing.assert_close(
        chunk(policy, batch),
        chunk(policy, batch_without_image),
    )


def test_motion_model_requires_the_state(tmp_path):
    config = CoDiGMotionConfig(**SMALL)
    from lerobot.configs import FeatureType, PolicyFeature

    config.input_features = {"observation.environment_state": PolicyFeature(FeatureType.ENV, (4,))}
    config.output_features = {"action": PolicyFeature(FeatureType.ACTION, (4,))}
    with pytest.raises(ValueError, match=r"needs 'observation.state'.*observation.environment_state"):
        CoDiGMotionPolicy(config)


# --- codig_guidance: freezing, normalization, composition -------------------------------------


def test_prior_is_frozen_during_guidance_training(trained_codig):
    policy = trained_codig["policy"]
    after = policy.model.prior.state_dict()
    for key, before in trained_codig["prior_before"].items():
        assert torch.equal(before, after[key]), key
    optimized = {id(p) for group in trained_codig["optimizer"].param_groups for p in group["params"]}
    assert optimized == {id(p) for p in policy.model.guidance.parameters()}
    assert all(not p.requires_grad for p in policy.model.prior.parameters())
    policy.train()
    assert policy.model.guidance.training and not policy.model.prior.training
    assert not any(module.training for module in policy.model.prior.modules())


def test_guidance_actually_learns(trained_codig):
    guidance_out = trained_codig["policy"].model.guidance.dit.final_layer.linear.weight
    assert guidance_out.abs().sum() > 0  # moved away from its adaLN-Zero initialisation


def test_state_and_action_use_the_priors_statistics_images_the_visual_datasets(trained_codig, prior_folder):
    stats = normalizer_stats(trained_codig["preprocessor"])
    prior_stats = load_file(str(prior_folder / "policy_preprocessor_step_3_normalizer_processor.safetensors"))
    visual_stats = trained_codig["dataset"].meta.stats
    for key in ("action.min", "action.max", "observation.state.min", "observation.state.max"):
        torch.testing.assert_close(stats[key], prior_stats[key])
    assert not torch.allclose(stats["action.max"], torch.as_tensor(visual_stats["action"]["max"]).float())
    torch.testing.assert_close(
        stats["observation.image.mean"].flatten(),
        torch.as_tensor(visual_stats["observation.image"]["mean"]).float().flatten(),
    )


def test_fresh_codig_samples_exactly_like_its_prior(data, prior_folder):
    config = guidance_config(prior_folder)
    dataset = load_for_policy(data / "visual", config)
    codig, preprocessor, _ = build(config, dataset)
    prior = CoDiGMotionPolicy.from_pretrained(prior_folder)
    batch = sample_batch(dataset, preprocessor)
    codig.reset(), prior.reset()
    torch.testing.assert_close(chunk(codig, batch), chunk(prior, batch))


def test_codig_checkpoint_is_self_contained(trained_codig, prior_folder, tmp_path):
    """Delete the prior's folder: the CoDiG checkpoint still loads and acts identically."""
    # Train a CoDiG policy against a prior copy, then delete that copy.
    moved_prior = tmp_path / "prior_copy"
    shutil.copytree(prior_folder, moved_prior)
    config = guidance_config(moved_prior)
    dataset = trained_codig["dataset"]
    policy, preprocessor, postprocessor = build(config, dataset)
    train_steps(policy, preprocessor, dataset, steps=2)
    codig_copy = save_checkpoint(policy, preprocessor, postprocessor, tmp_path / "codig")
    reference = CoDiGPolicy.from_pretrained(codig_copy)
    shutil.rmtree(moved_prior)
    assert not moved_prior.exists()
    loaded = CoDiGPolicy.from_pretrained(codig_copy)
    assert loaded.config.prior_config["type"] == "codig_motion"
    assert loaded.config.motion_prior_path == str(moved_prior)  # where it came from, recorded
    loaded_pre, _ = make_pre_post_processors(loaded.config, pretrained_path=str(codig_copy))
    batch = sample_batch(dataset, loaded_pre)
    for candidate in (reference, loaded, policy.eval()):
        candidate.reset()
    expected = chunk(policy, batch)
    torch.testing.assert_close(chunk(loaded, batch), expected)
    torch.testing.assert_close(chunk(reference, batch), expected)


@pytest.mark.parametrize("policy_type", ["codig_motion", "codig_dit"])
def test_save_load_round_trip(data, policy_type, tmp_path):
    config_class = {"codig_motion": CoDiGMotionConfig, "codig_dit": CoDiGDiTConfig}[policy_type]
    policy_class = {"codig_motion": CoDiGMotionPolicy, "codig_dit": CoDiGDiTPolicy}[policy_type]
    config = config_class(**SMALL)
    dataset = load_for_policy(data / "visual", config)
    policy, preprocessor, postprocessor = build(config, dataset)
    train_steps(policy, preprocessor, dataset, steps=3)
    save_checkpoint(policy, preprocessor, postprocessor, tmp_path / "ckpt")
    loaded = policy_class.from_pretrained(tmp_path / "ckpt")
    for key, value in policy.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    loaded_pre, _ = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path / "ckpt"))
    batch = sample_batch(dataset, loaded_pre)
    policy.eval().reset(), loaded.reset()
    torch.testing.assert_close(chunk(policy, batch), chunk(loaded, batch))


def test_select_action_runs_chunks_through_the_action_queue(trained_codig):
    policy, dataset, preprocessor = (
        trained_codig["policy"].eval(),
        trained_codig["dataset"],
        trained_codig["preprocessor"],
    )
    frame = preprocessor(
        {key: value.unsqueeze(0) if torch.is_tensor(value) else [value] for key, value in dataset[0].items()}
    )
    observation = {key: frame[key][:, -1] for key in ("observation.state", "observation.image")}
    policy.reset()
    calls = []
    original = policy.predict_action_chunk
    policy.predict_action_chunk = lambda batch, noise=None: calls.append(1) or original(batch, noise=noise)
    actions = [policy.select_action(observation) for _ in range(SMALL["n_action_steps"] + 1)]
    assert len(calls) == 2  # one chunk of n_action_steps, then a new one
    assert all(action.shape == (1, 4) for action in actions)
    with pytest.raises(KeyError, match="observation.image"):
        policy.reset()
        policy.select_action({"observation.state": observation["observation.state"]})


def test_nested_guidance_stacks_on_a_codig_prior(data, trained_codig):
    """Eq. 9: a codig_guidance checkpoint as the prior of another guidance model."""
    config = guidance_config(trained_codig["folder"])
    dataset = load_for_policy(data / "visual", config)
    stacked, preprocessor, _ = build(config, dataset)
    assert stacked.config.prior_config["type"] == "codig_guidance"
    assert stacked.config.prior_config["prior_config"]["type"] == "codig_motion"
    first = CoDiGPolicy.from_pretrained(trained_codig["folder"])
    batch = sample_batch(dataset, preprocessor)
    stacked.reset(), first.reset()
    torch.testing.assert_close(  # a fresh third model adds nothing yet
        chunk(stacked, batch), chunk(first, batch)
    )
    optimizer, _ = train_steps(stacked, preprocessor, dataset, steps=2)
    optimized = {id(p) for group in optimizer.param_groups for p in group["params"]}
    assert optimized == {id(p) for p in stacked.model.guidance.parameters()}


def test_dit_initialised_from_a_motion_model_predicts_like_it(data, prior_folder):
    config = CoDiGDiTConfig(**SMALL, init_from=str(prior_folder))
    dataset = load_for_policy(data / "visual", config)
    dit, preprocessor, _ = build(config, dataset)
    motion = CoDiGMotionPolicy.from_pretrained(prior_folder)
    batch = sample_batch(dataset, preprocessor)
    dit.eval().reset(), motion.reset()
    torch.testing.assert_close(chunk(dit, batch), chunk(motion, batch))


# --- errors that must stop training before it starts -----------------------------------------


@pytest.mark.parametrize(
    ("dataset_name", "overrides", "message"),
    [
        ("visual_3d_action", {}, r"action dimension: prior \(4,\) vs dataset \(3,\)"),
        ("visual_5d_state", {}, r"observation.state dimension: prior \(4,\) vs dataset \(5,\)"),
        ("visual", {"horizon": 12}, r"horizon: prior 8 vs guidance 12 \(set --policy.horizon=8\)"),
        ("visual", {"n_obs_steps": 1, "n_action_steps": 4}, r"n_obs_steps: prior 2 vs guidance 1"),
        ("visual", {"num_train_timesteps": 50}, r"num_train_timesteps: prior 100 vs guidance 50"),
        (
            "visual",
            {"beta_schedule": "linear"},
            r"beta_schedule: prior 'squaredcos_cap_v2' vs guidance 'linear'",
        ),
    ],
)
def test_prior_mismatch_fails_before_training(data, prior_folder, dataset_name, overrides, message):
    config = guidance_config(prior_folder, **overrides)
    dataset = load_for_policy(data / dataset_name, config)
    with pytest.raises(ValueError, match=message):
        build(config, dataset)


def test_missing_prior_path_and_missing_folder(data, tmp_path):
    dataset = load_for_policy(data / "visual", guidance_config(tmp_path))
    with pytest.raises(ValueError, match="needs a prior: set --policy.motion_prior_path"):
        build(CoDiGConfig(**SMALL), dataset)
    with pytest.raises(FileNotFoundError, match=r"motion_prior_path='.*nowhere': no such folder"):
        build(guidance_config(tmp_path / "nowhere"), dataset)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="the folder has no config.json"):
        build(guidance_config(tmp_path / "empty"), dataset)


def test_corrupted_prior_weights_name_the_file(data, prior_folder, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(prior_folder, broken)
    weights = broken / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    dataset = load_for_policy(data / "visual", guidance_config(broken))
    with pytest.raises(ValueError, match=r"weights file .*broken/model.safetensors is unreadable"):
        build(guidance_config(broken), dataset)


def test_prior_of_the_wrong_type_is_rejected(data, tmp_path):
    config = CoDiGDiTConfig(**SMALL)
    dataset = load_for_policy(data / "visual", config)
    dit, preprocessor, postprocessor = build(config, dataset)
    save_checkpoint(dit, preprocessor, postprocessor, tmp_path / "dit")
    with pytest.raises(ValueError, match=r"is a 'codig_dit' checkpoint; a CoDiG prior must be one of"):
        build(guidance_config(tmp_path / "dit"), dataset)
    with pytest.raises(
        ValueError, match=r"init_from=.* is a 'codig_dit' checkpoint; init_from needs a codig_motion"
    ):
        build(CoDiGDiTConfig(**SMALL, init_from=str(tmp_path / "dit")), dataset)


def test_non_epsilon_prediction_type_is_rejected():
    with pytest.raises(ValueError, match=r"prediction_type='sample'.*--policy.prediction_type=epsilon"):
        CoDiGConfig(**SMALL, prediction_type="sample")


def test_bad_scheduler_type_is_rejected():
    with pytest.raises(ValueError, match=r"noise_scheduler_type='PNDM'.*DDPM"):
        CoDiGMotionConfig(**SMALL, noise_scheduler_type="PNDM")


def test_ddim_sampling_with_fewer_steps(data, prior_folder):
    config = CoDiGMotionConfig(**{**SMALL, "noise_scheduler_type": "DDIM", "num_inference_steps": 4})
    dataset = load_for_policy(data / "motion", config)
    policy, preprocessor, _ = build(config, dataset)
    batch = sample_batch(dataset, preprocessor)
    policy.eval().reset()
    actions = chunk(policy, batch)
    assert actions.shape == (2, SMALL["n_action_steps"], 4) and torch.isfinite(actions).all()
    assert type(policy.noise_scheduler).__name__ == "DDIMScheduler"


# --- the Hub, offline, through huggingface_hub's real resolution -----------------------------


@pytest.fixture
def hub_cache(tmp_path, monkeypatch):
    cache = tmp_path / "hub"
    cache.mkdir()
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    return cache


def test_prior_and_codig_policy_load_by_repo_id_offline(data, prior_folder, trained_codig, hub_cache):
    write_hub_cache(hub_cache, "someone/codig-prior", prior_folder, commit="a" * 40)
    write_hub_cache(hub_cache, "someone/codig-policy", trained_codig["folder"], commit="b" * 40)
    config = guidance_config("someone/codig-prior")
    dataset = load_for_policy(data / "visual", config)
    policy, _, _ = build(config, dataset)
    assert policy.config.motion_prior_commit == "a" * 40
    for key, value in policy.model.prior.state_dict().items():
        assert torch.equal(value, trained_codig["policy"].model.prior.state_dict()[key])
    loaded = CoDiGPolicy.from_pretrained("someone/codig-policy")
    for key, value in trained_codig["policy"].state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key


def test_repo_id_missing_from_the_offline_cache_says_how_to_fix_it(data, hub_cache):
    config = guidance_config("someone/not-downloaded")
    dataset = load_for_policy(data / "visual", config)
    with pytest.raises(
        FileNotFoundError, match=r"not in the local Hugging Face cache.*hf download someone/not-downloaded"
    ):
        build(config, dataset)
