"""What the three CoDiG policy types share: building networks and schedulers from a config, and
LeRobot's action-chunking interface (observation/action queues, ``select_action``,
``predict_action_chunk``)."""

from __future__ import annotations

import hashlib
import sys
from collections import deque
from pathlib import Path
from typing import Any

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from huggingface_hub.errors import LocalEntryNotFoundError
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.device_utils import resolve_safetensors_device
from safetensors import SafetensorError
from safetensors.torch import load_model as load_model_as_safetensor
from torch import Tensor, nn

from lerobot_codig.composition import (
    composition_terms,
    denoising_loss,
    require_epsilon_prediction,
    sample_actions,
)
from lerobot_codig.networks.denoiser import ConditionalDenoiser
from lerobot_codig.networks.dit import ActionDiT
from lerobot_codig.networks.observation_encoder import ObservationEncoder
from lerobot_codig.networks.stacked import StackedDenoiser, can_stack
from lerobot_policy_codig.common.checkpoints import (
    CheckpointNotCachedError,
    CorruptCheckpointError,
    non_finite_tensors,
    not_cached_message,
    saved_features,
    unreadable_weights_message,
)
from lerobot_policy_codig.common.configuration_common import CoDiGBaseConfig

# A policy buffer (saved in model.safetensors) counting the optimizer steps trained so far.
TRAINING_STEP_KEY = "training_step"


class NonFiniteLossError(FloatingPointError):
    """The training loss became NaN or infinite; raised before that step's backward pass."""


class FeatureMismatchError(ValueError):
    """The env (or dataset) a checkpoint is used with lacks an input it was trained on, or has another
    shape."""


def make_noise_scheduler(config: CoDiGBaseConfig) -> DDPMScheduler | DDIMScheduler:
    """diffusers' DDPMScheduler (ancestral sampling, Eq. 13) or DDIMScheduler (fewer steps)."""
    kwargs: dict[str, Any] = {
        "num_train_timesteps": config.num_train_timesteps,
        "beta_start": config.beta_start,
        "beta_end": config.beta_end,
        "beta_schedule": config.beta_schedule,
        "clip_sample": config.clip_sample,
        "clip_sample_range": config.clip_sample_range,
        "prediction_type": config.prediction_type,
    }
    if config.noise_scheduler_type == "DDPM":
        scheduler = DDPMScheduler(variance_type=config.variance_type, **kwargs)
    else:
        scheduler = DDIMScheduler(**kwargs)
    require_epsilon_prediction(scheduler, owner=f"{config.type} noise scheduler")
    return scheduler


def build_denoiser(config: CoDiGBaseConfig) -> ConditionalDenoiser:
    """eps(x_t, y, t) over the inputs listed in ``config.input_features``."""
    state = config.robot_state_feature
    encoder = ObservationEncoder(
        n_obs_steps=config.n_obs_steps,
        state_key=OBS_STATE if state is not None else None,
        state_dim=state.shape[0] if state is not None else 0,
        extra_state_keys=config.extra_state_keys,
        camera_keys=config.camera_keys,
        image_size=tuple(config.image_size),
        vision_backbone=config.vision_backbone,
        vision_channels=tuple(config.vision_channels),
        vision_patch_size=config.vision_patch_size,
        image_feature_dim=config.image_feature_dim,
        pretrained_backbone_weights=config.pretrained_backbone_weights,
    )
    dit = ActionDiT(
        action_dim=config.action_feature.shape[0],
        horizon=config.horizon,
        conditioning_dim=encoder.output_dim,
        size=config.dit_size,
        mlp_ratio=config.dit_mlp_ratio,
        dropout=config.dit_dropout,
    )
    return ConditionalDenoiser(encoder, dit)


class CoDiGPolicyBase(PreTrainedPolicy):
    """LeRobot's chunked-action interface around a noise model ``self.model`` (a denoiser).

    Subclasses build ``self.model`` in ``_build_model`` and define the training loss in
    ``compute_loss``; sampling (Eq. 13) is the same for all of them.
    """

    # PreTrainedPolicy requires these on every subclass; each policy type sets its own.
    config_class = CoDiGBaseConfig
    name = "codig_base"
    config: CoDiGBaseConfig

    def __init__(self, config: CoDiGBaseConfig, **kwargs: Any):
        super().__init__(config)
        config.validate_features()
        self.noise_scheduler = make_noise_scheduler(config)
        self.model = self._build_model(**kwargs)
        # Training steps done so far. Saved with the weights, so a resumed run goes on counting; it
        # names the step of a non-finite loss and seeds each step's diffusion noise (_step_generator).
        self.register_buffer(TRAINING_STEP_KEY, torch.zeros((), dtype=torch.long))
        self._stacked_sampler: tuple[tuple, StackedDenoiser] | None = None
        self.reset()

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, revision: str | None = None, **kwargs):
        source = str(pretrained_name_or_path)
        given = _features_given_to_make_policy()
        try:
            if given is not None:  # lerobot-eval / lerobot-train: check the env or dataset first
                check_features_match(cls.name, source, saved_features(source, revision), *given)
            # A saved checkpoint carries all its weights: the model must not re-read the checkpoints
            # it was initialised from (motion_prior_path, init_from), which may no longer exist.
            return super().from_pretrained(
                pretrained_name_or_path, revision=revision, loading_checkpoint=True, **kwargs
            )
        except CheckpointNotCachedError:
            raise
        except LocalEntryNotFoundError as error:
            raise CheckpointNotCachedError(not_cached_message("policy.path", source, revision)) from error

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        """LeRobot's loader, with errors that name the file: unreadable (truncated, corrupted), weights
        that do not fit the config, missing or unexpected tensors, NaN or infinite values."""
        try:
            missing, unexpected = load_model_as_safetensor(
                model, model_file, strict=False, device=resolve_safetensors_device(map_location)
            )
        except (SafetensorError, OSError) as error:
            folder = str(Path(model_file).parent)
            raise CorruptCheckpointError(
                unreadable_weights_message(f"{cls.name} policy.path", folder, model_file, error)
            ) from error
        except RuntimeError as error:  # size mismatches
            raise CorruptCheckpointError(
                f"{cls.name} policy.path: the weights in {model_file} do not fit the network that its "
                f"config.json describes: {error}. The checkpoint's files are inconsistent; re-export it."
            ) from error
        missing = [key for key in missing if key != TRAINING_STEP_KEY]  # absent from older checkpoints
        if missing or unexpected:
            raise CorruptCheckpointError(
                f"{cls.name} policy.path: {model_file} does not hold the weights of the network that its "
                f"config.json describes (missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
                f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}). "
                "Re-export the checkpoint."
            )
        bad = non_finite_tensors(model.state_dict())
        if bad:
            raise CorruptCheckpointError(
                f"{cls.name} policy.path: {model_file} holds NaN or infinite values in {len(bad)} tensor(s) "
                f"({bad[:5]}{'...' if len(bad) > 5 else ''}): the file is corrupted, or was saved after "
                "training diverged. Use an earlier checkpoint."
            )
        return model

    # --- to be provided by each type -------------------------------------------------------
    def _build_model(self, loading_checkpoint: bool = False, **kwargs: Any) -> nn.Module:
        """``loading_checkpoint`` is True inside ``from_pretrained`` (weights follow from the file)."""
        raise NotImplementedError

    def compute_loss(
        self,
        observations: dict[str, Tensor],
        actions: Tensor,
        action_is_pad: Tensor | None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """The training loss; every random draw (t, eps_0, observation noise) comes from ``generator``.

        By default the plain denoising loss: Eq. 7 over all inputs (``codig_dit``), which is Eq. 15
        when the inputs are proprioception only (``codig_motion``). ``codig_guidance`` overrides it.
        """
        return denoising_loss(
            self.model, self.noise_scheduler, actions, observations, action_is_pad, generator
        )

    # --- LeRobot policy interface -----------------------------------------------------------
    @property
    def observation_keys(self) -> list[str]:
        return list(self.config.input_features)

    @property
    def num_inference_steps(self) -> int:
        return self.config.num_inference_steps or self.config.num_train_timesteps

    def get_optim_params(self) -> list[nn.Parameter]:
        return [parameter for parameter in self.parameters() if parameter.requires_grad]

    def train(self, mode: bool = True):
        super().train(mode)
        if mode:
            self._stacked_sampler = None  # training changes the weights: free the sampling copy
        return self

    def _sampling_denoiser(self):
        """The noise model that sampling runs: ``self.model``'s terms ``sum_i w_i eps_i`` with their DiTs
        stacked into one batched network (``networks/stacked.py``), so that a composed policy's denoising
        step costs about one DiT's step at batch 1. Falls back to ``self.model`` when the terms are not
        plain DiT denoisers of one architecture, or in training mode (dropout).

        The stacked weights are copies; they are rebuilt when any source parameter changed (an optimizer
        step, ``load_state_dict``, ``.to()``) and dropped by ``train()``.
        """
        terms = composition_terms(self.model)
        if self.training or not all(isinstance(denoiser, ConditionalDenoiser) for denoiser, _ in terms):
            return self.model
        dits = [denoiser.dit for denoiser, _ in terms]
        if not can_stack(dits):
            return self.model
        key = tuple(scale for _, scale in terms) + tuple(
            (parameter.data_ptr(), parameter._version) for dit in dits for parameter in dit.parameters()
        )
        if self._stacked_sampler is None or self._stacked_sampler[0] != key:
            self._stacked_sampler = (key, StackedDenoiser(terms))
        return self._stacked_sampler[1]

    def reset(self) -> None:
        """Clear the observation and action queues; called by LeRobot on ``env.reset()``."""
        self._queues = {key: deque(maxlen=self.config.n_obs_steps) for key in self.observation_keys}
        self._queues[ACTION] = deque(maxlen=self.config.n_action_steps)

    def _observations(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """The model's inputs from a batch, each as (batch, n_obs_steps, ...)."""
        observations = {}
        for key, feature in self.config.input_features.items():
            if key not in batch:
                raise KeyError(
                    f"{self.config.type}: input feature '{key}' is missing from the batch, which has "
                    f"{sorted(batch)}. The policy was trained with inputs {sorted(self.config.input_features)}."
                )
            value = batch[key]
            if value.ndim == len(feature.shape) + 1:
                # A single step without the time axis: repeat it, as the queues do at an episode's start.
                value = value.unsqueeze(1).expand(-1, self.config.n_obs_steps, *value.shape[1:])
            if value.shape[1] != self.config.n_obs_steps:
                raise ValueError(
                    f"{self.config.type}: '{key}' has {value.shape[1]} observation steps (shape "
                    f"{tuple(value.shape)}), the policy uses n_obs_steps={self.config.n_obs_steps}."
                )
            observations[key] = value
        return observations

    @torch.inference_mode()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """The ``n_action_steps`` actions to execute from the current step, shape (batch, n, action_dim).

        Uses the observation queues when ``select_action`` filled them, otherwise the batch as given.
        """
        if any(len(self._queues[key]) > 0 for key in self.observation_keys):
            observations = {key: torch.stack(list(self._queues[key]), dim=1) for key in self.observation_keys}
        else:
            observations = self._observations(batch)
        batch_size = next(iter(observations.values())).shape[0]
        action_shape = (batch_size, self.config.horizon, self.config.action_feature.shape[0])
        actions = sample_actions(
            self._sampling_denoiser(),
            self.noise_scheduler,
            observations,
            action_shape,
            self.num_inference_steps,
            initial_noise=noise,
        )
        start = self.config.n_obs_steps - 1
        return actions[:, start : start + self.config.n_action_steps]

    @torch.inference_mode()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One action per call; a new chunk is sampled when the previous one is used up."""
        self._queues = populate_queues(
            self._queues, {key: batch[key] for key in self.observation_keys if key in batch}
        )
        missing = [key for key in self.observation_keys if len(self._queues[key]) == 0]
        if missing:
            raise KeyError(
                f"{self.config.type}: the observation lacks {missing}, which the policy was trained on "
                f"(inputs {sorted(self.observation_keys)}); the env provides {sorted(batch)}."
            )
        if len(self._queues[ACTION]) == 0:
            chunk = self.predict_action_chunk(batch, noise=noise)
            self._queues[ACTION].extend(chunk.transpose(0, 1))
        return self._queues[ACTION].popleft()

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        action_is_pad = batch.get("action_is_pad") if self.config.do_mask_loss_for_padding else None
        generator = None
        if self.training:
            with torch.no_grad():
                self.training_step += 1
            generator = self._step_generator(int(self.training_step), batch[ACTION].device)
        loss = self.compute_loss(self._observations(batch), batch[ACTION], action_is_pad, generator)
        if not bool(torch.isfinite(loss)):
            # Before backward and the optimizer step: the weights, and every checkpoint written so
            # far, stay as they were.
            raise NonFiniteLossError(self._non_finite_loss_message(loss, batch))
        return loss, {}

    def _step_generator(self, step: int, device: torch.device) -> torch.Generator:
        """The random generator of training step ``step``, seeded by (torch's seed, step, rank).

        Drawing from torch's global generator instead would make a resumed run differ from an
        uninterrupted one: every new DataLoader iterator draws its base seed from it, so the draws after
        a resume are shifted. torch's seed is the one lerobot-train sets from ``--seed`` (and restores on
        ``--resume``); the rank makes each process draw its own noise under ``accelerate launch``.
        """
        distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
        rank = torch.distributed.get_rank() if distributed else 0
        key = f"{torch.initial_seed()}:{step}:{rank}".encode()
        seed = int.from_bytes(hashlib.blake2b(key, digest_size=8).digest(), "little") & (2**63 - 1)
        return torch.Generator(device=device).manual_seed(seed)

    def _non_finite_loss_message(self, loss: Tensor, batch: dict[str, Tensor]) -> str:
        step = int(self.training_step)
        if self.training:
            where = (
                f"the training loss is {loss.item()} at training step {step} (lerobot-train's step:{step}). "
                "Training stops before this step's update, so the weights and every checkpoint written so far "
                "are untouched."
            )
        else:
            where = f"the loss of an evaluation batch is {loss.item()} (after training step {step})."
        lines = [
            f"{self.config.type}: {where}",
            "Batch statistics (after normalization, as the policy saw them):",
        ]
        for key, value in batch.items():
            if not torch.is_tensor(value):
                continue
            if value.dtype == torch.bool:
                lines.append(f"  {key}: shape {tuple(value.shape)} true {int(value.sum())}/{value.numel()}")
                continue
            if not torch.is_floating_point(value):
                continue  # bookkeeping (index, episode_index, ...)
            finite = value[torch.isfinite(value)]
            stats = (
                f"min {finite.min().item():.4g} max {finite.max().item():.4g} mean {finite.mean().item():.4g}"
                if finite.numel()
                else "no finite value"
            )
            lines.append(
                f"  {key}: shape {tuple(value.shape)} {stats} "
                f"nan {int(torch.isnan(value).sum())} inf {int(torch.isinf(value).sum())}"
            )
        bad = non_finite_tensors(dict(self.named_parameters()))
        if bad:
            lines.append(
                f"Parameters: {len(bad)} tensor(s) are already non-finite ({bad[:3]}...): an earlier update "
                f"(before step {step}) diverged, so a checkpoint written after it is bad too; use an "
                "earlier one."
            )
        else:
            lines.append("Parameters: all finite (the last checkpoint is a good state).")
        lines.append(
            "Fixes: NaN/inf in a batch means bad data or statistics (check the dataset and meta/stats.json); "
            "otherwise lower --policy.optimizer_lr, or keep --optimizer.grad_clip_norm > 0."
        )
        return "\n".join(lines)


def _features_given_to_make_policy() -> tuple[dict[str, PolicyFeature], dict[str, str], str] | None:
    """The features that LeRobot's ``make_policy`` derived from the env (or dataset), if it is our caller.

    ``lerobot-eval`` builds the env, then calls ``make_policy(cfg, env_cfg=...)``, which computes the env's
    features (``env_to_policy_features``) but hands the policy only the action part of them (in
    ``cfg.output_features``); LeRobot 0.6.1 checks nothing else about inputs (a missing camera passes
    its visual check). So ``from_pretrained`` reads them from ``make_policy``'s frame, which lets it fail
    before the first rollout, with the key named. Returns ``(features, rename_map, description)``, or
    None when ``from_pretrained`` was called some other way.
    """
    frame = sys._getframe(1)
    for _ in range(6):
        frame = frame.f_back
        if frame is None:
            return None
        in_factory = frame.f_globals.get("__name__") == "lerobot.policies.factory"
        if frame.f_code.co_name == "make_policy" and in_factory:
            local = frame.f_locals
            features = local.get("features")
            if not isinstance(features, dict):
                return None
            env_cfg, ds_meta = local.get("env_cfg"), local.get("ds_meta")
            if env_cfg is not None:
                where = f"env '{getattr(env_cfg, 'type', type(env_cfg).__name__)}'"
            else:
                where = f"dataset '{getattr(ds_meta, 'repo_id', '?')}'"
            return features, dict(local.get("rename_map") or {}), where
    return None


def _describe(feature: PolicyFeature) -> str:
    return f"{feature.type.name} {tuple(feature.shape)}"


def check_features_match(
    policy_type: str,
    source: str,
    saved: dict[str, dict[str, PolicyFeature]],
    provided: dict[str, PolicyFeature],
    rename_map: dict[str, str],
    where: str,
) -> None:
    """Every input the checkpoint was trained on must be provided, with the same shape (for cameras,
    the same channels: images are resized inside the policy), and the action must have the same shape."""
    provided = {rename_map.get(key, key): feature for key, feature in provided.items()}
    available = sorted(key for key, feature in provided.items() if feature.type is not FeatureType.ACTION)
    problems = []
    for key, feature in saved["input_features"].items():
        if key not in provided:
            hint = (
                "Use an env configuration that renders this camera (e.g. an obs_type with pixels), or map "
                f'one of its cameras to it with --rename_map=\'{{"<env key>": "{key}"}}\'.'
                if feature.type is FeatureType.VISUAL
                else f'Provide it, or map a key to it with --rename_map=\'{{"<key>": "{key}"}}\'.'
            )
            problems.append(
                f"'{key}' ({_describe(feature)}) is missing: the policy was trained on it, and the {where} "
                f"provides {available}. {hint}"
            )
            continue
        given = provided[key]
        visual = feature.type is FeatureType.VISUAL
        same = given.shape[:1] == feature.shape[:1] if visual else given.shape == feature.shape
        if not same:
            what = "channels" if visual else "shape"
            problems.append(
                f"'{key}' has {what} {tuple(given.shape)} in the {where}, but the policy was trained with "
                f"{tuple(feature.shape)}. Use an env/dataset with the training data's layout, or retrain."
            )
    for key, feature in saved["output_features"].items():
        given = provided.get(key)
        if given is not None and given.shape != feature.shape:
            problems.append(
                f"'{key}' has shape {tuple(given.shape)} in the {where}, but the policy outputs "
                f"{tuple(feature.shape)}: it was trained for another action space."
            )
    if problems:
        raise FeatureMismatchError(
            f"{policy_type} checkpoint {source!r} does not fit the {where} "
            "(checked before any rollout):\n  - " + "\n  - ".join(problems)
        )
