"""What the three CoDiG policy types share: building networks and schedulers from a config, and
LeRobot's action-chunking interface (observation/action queues, ``select_action``,
``predict_action_chunk``)."""

from __future__ import annotations

from collections import deque
from typing import Any

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from lerobot_codig.composition import require_epsilon_prediction, sample_actions
from lerobot_codig.networks.denoiser import ConditionalDenoiser
from lerobot_codig.networks.dit import ActionDiT
from lerobot_codig.networks.observation_encoder import ObservationEncoder
from lerobot_codig.policies.common.configuration_common import CoDiGBaseConfig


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
        self.reset()

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, **kwargs):
        # A saved checkpoint carries all its weights: the model must not re-read the checkpoints it
        # was initialised from (motion_prior_path, init_from), which may no longer exist.
        return super().from_pretrained(pretrained_name_or_path, loading_checkpoint=True, **kwargs)

    # --- to be provided by each type -------------------------------------------------------
    def _build_model(self, loading_checkpoint: bool = False, **kwargs: Any) -> nn.Module:
        """``loading_checkpoint`` is True inside ``from_pretrained`` (weights follow from the file)."""
        raise NotImplementedError

    def compute_loss(self, observations: dict[str, Tensor], actions: Tensor, action_is_pad: Tensor | None) -> Tensor:
        raise NotImplementedError

    # --- LeRobot policy interface -----------------------------------------------------------
    @property
    def observation_keys(self) -> list[str]:
        return list(self.config.input_features)

    @property
    def num_inference_steps(self) -> int:
        return self.config.num_inference_steps or self.config.num_train_timesteps

    def get_optim_params(self) -> list[nn.Parameter]:
        return [parameter for parameter in self.parameters() if parameter.requires_grad]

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
            self.model,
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
        self._queues = populate_queues(self._queues, {key: batch[key] for key in self.observation_keys if key in batch})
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
        loss = self.compute_loss(self._observations(batch), batch[ACTION], action_is_pad)
        return loss, {}
