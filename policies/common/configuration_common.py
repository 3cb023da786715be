"""Configuration shared by the three CoDiG policy types (not registered itself)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig, DiffuserSchedulerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_codig.networks.dit import DIT_PRESETS, DiTSize

NOISE_SCHEDULER_TYPES = ("DDPM", "DDIM")

# Settings that define the forward diffusion process: a guidance model and its prior must agree on
# all of them, or eps_theta and eps_phi would not be predicting the same noise (Eq. 14).
DIFFUSION_PROCESS_FIELDS = (
    "num_train_timesteps",
    "beta_schedule",
    "beta_start",
    "beta_end",
    "prediction_type",
)


@dataclass
class CoDiGBaseConfig(PreTrainedConfig):
    """Fields common to ``codig_motion``, ``codig_guidance`` and ``codig_dit``.

    Observation/action chunking follows LeRobot's diffusion policy: ``n_obs_steps`` observations
    (the current one and earlier ones), a chunk of ``horizon`` actions starting at the first
    observation, of which ``n_action_steps`` are executed starting from the current step.
    """

    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MIN_MAX,
            "ENV": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    # Frames at the end of each episode that cannot start a full chunk (as LeRobot's diffusion).
    drop_n_last_frames: int = 7

    # Network: a DiT preset ("tiny", "small", "base"), each dimension overridable.
    dit_preset: str = "tiny"
    dit_hidden_dim: int | None = None
    dit_depth: int | None = None
    dit_num_heads: int | None = None
    dit_mlp_ratio: float = 4.0
    dit_dropout: float = 0.0

    # Vision (used only by types that see cameras).
    vision_backbone: str = "conv"
    vision_channels: tuple[int, ...] = (32, 64, 128)
    vision_patch_size: int = 4  # the conv backbone's patchify stem
    image_feature_dim: int = 64
    image_size: tuple[int, int] = (96, 96)
    pretrained_backbone_weights: str | None = None

    # Diffusion process (diffusers' schedulers). The reverse kernel is the paper's Eq. 13, with
    # variance 1 - alpha_t ("fixed_large"). The predicted x_0 is clipped to the normalized action
    # range, as in LeRobot's diffusion policy: without it Eq. 13 amplifies eps errors by
    # 1/sqrt(alpha_t) (~30 at the last steps of the cosine schedule) and learned samplers diverge.
    noise_scheduler_type: str = "DDPM"
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    beta_start: float = 0.0001
    beta_end: float = 0.02
    prediction_type: str = "epsilon"
    variance_type: str = "fixed_large"
    clip_sample: bool = True
    clip_sample_range: float = 1.0
    num_inference_steps: int | None = None

    do_mask_loss_for_padding: bool = False

    # Optimiser: Adam with lr 1e-4 as in the paper (after Peebles & Xie).
    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 0.0
    scheduler_name: str = "cosine"
    scheduler_warmup_steps: int = 500

    def __post_init__(self):
        super().__post_init__()
        if self.dit_preset not in DIT_PRESETS:
            raise ValueError(
                f"dit_preset={self.dit_preset!r} is unknown; choose one of {sorted(DIT_PRESETS)}."
            )
        if self.noise_scheduler_type not in NOISE_SCHEDULER_TYPES:
            raise ValueError(
                f"noise_scheduler_type={self.noise_scheduler_type!r} is not supported; "
                f"choose one of {list(NOISE_SCHEDULER_TYPES)}."
            )
        if self.prediction_type != "epsilon":
            raise ValueError(
                f"prediction_type={self.prediction_type!r}: CoDiG composes noise predictions (Eq. 14), which "
                "is only defined for epsilon prediction. Set --policy.prediction_type=epsilon."
            )
        if self.n_action_steps > self.horizon - self.n_obs_steps + 1:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} must be <= horizon - n_obs_steps + 1 = "
                f"{self.horizon - self.n_obs_steps + 1} (horizon={self.horizon}, n_obs_steps={self.n_obs_steps})."
            )
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise ValueError(
                f"image_size must be two positive integers (height, width), got {self.image_size}."
            )

    @property
    def dit_size(self) -> DiTSize:
        preset = DIT_PRESETS[self.dit_preset]
        return DiTSize(
            hidden_dim=self.dit_hidden_dim or preset.hidden_dim,
            depth=self.dit_depth or preset.depth,
            num_heads=self.dit_num_heads or preset.num_heads,
        )

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
        )

    def get_scheduler_preset(self) -> DiffuserSchedulerConfig:
        return DiffuserSchedulerConfig(name=self.scheduler_name, num_warmup_steps=self.scheduler_warmup_steps)

    def _require_state_and_action(self) -> None:
        if self.robot_state_feature is None:
            present = sorted(self.input_features or {})
            raise ValueError(
                f"{self.type} needs '{OBS_STATE}' among the input features (the proprioception y^r), "
                f"but the dataset/env provides {present}. Use a dataset with '{OBS_STATE}', or map a key "
                f"to it with --rename_map."
            )
        if self.action_feature is None:
            present = sorted(self.output_features or {})
            raise ValueError(f"{self.type} needs an '{ACTION}' output feature, got {present}.")

    @property
    def camera_keys(self) -> list[str]:
        return sorted(self.image_features)

    @property
    def extra_state_keys(self) -> dict[str, int]:
        """Non-camera, non-proprioception vector inputs (e.g. ``observation.environment_state``)."""
        return {
            key: feature.shape[0]
            for key, feature in sorted((self.input_features or {}).items())
            if feature.type is FeatureType.ENV
        }
