"""Observation encoders: proprioception and cameras to one conditioning vector per sample."""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn


class ConvImageEncoder(nn.Module):
    """A small CNN with GroupNorm, cheap enough to train on a CPU at 96x96.

    A patchify stem (kernel = stride = ``patch_size``) replaces full-resolution convolutions,
    which dominate the cost of small CNNs on a CPU (3x faster at 96x96 than a stride-2 stem);
    each further stage is a stride-2 3x3 convolution.
    """

    def __init__(
        self, channels: tuple[int, ...], feature_dim: int, patch_size: int = 4, in_channels: int = 3
    ):
        super().__init__()
        layers: list[nn.Module] = []
        previous = in_channels
        for index, width in enumerate(channels):
            convolution = (
                nn.Conv2d(previous, width, kernel_size=patch_size, stride=patch_size)
                if index == 0
                else nn.Conv2d(previous, width, kernel_size=3, stride=2, padding=1)
            )
            layers += [convolution, nn.GroupNorm(min(8, width), width), nn.SiLU()]
            previous = width
        self.backbone = nn.Sequential(*layers)
        self.head = nn.Linear(previous, feature_dim)

    def forward(self, images: Tensor) -> Tensor:
        return self.head(self.backbone(images).mean(dim=(-2, -1)))


class ResNet18ImageEncoder(nn.Module):
    """torchvision's ResNet-18 trunk with global average pooling (the paper-scale encoder)."""

    def __init__(self, feature_dim: int, pretrained_weights: str | None):
        super().__init__()
        import torchvision

        # Weights such as "ResNet18_Weights.IMAGENET1K_V1" need a download; None trains from scratch.
        resnet = torchvision.models.resnet18(weights=pretrained_weights)
        self.backbone = nn.Sequential(*list(resnet.children())[:-1])
        self.head = nn.Linear(512, feature_dim)

    def forward(self, images: Tensor) -> Tensor:
        return self.head(self.backbone(images).flatten(1))


class ObservationEncoder(nn.Module):
    """Encodes ``n_obs_steps`` of state and camera images into a flat conditioning vector.

    Images arrive as (batch, n_obs_steps, channels, H, W) per camera and are resized to
    ``image_size`` here, so a policy trained on 96x96 demos runs on an env that renders 480x480.
    One encoder is shared by all cameras; a learned per-camera embedding tells them apart.
    """

    def __init__(
        self,
        n_obs_steps: int,
        state_key: str | None,
        state_dim: int,
        extra_state_keys: dict[str, int],
        camera_keys: list[str],
        image_size: tuple[int, int],
        vision_backbone: str,
        vision_channels: tuple[int, ...],
        vision_patch_size: int,
        image_feature_dim: int,
        pretrained_backbone_weights: str | None,
    ):
        super().__init__()
        self.n_obs_steps = n_obs_steps
        self.state_key = state_key
        self.extra_state_keys = dict(extra_state_keys)
        self.camera_keys = list(camera_keys)
        self.image_size = tuple(image_size)
        self.image_encoder: nn.Module | None = None
        if self.camera_keys:
            if vision_backbone == "conv":
                self.image_encoder = ConvImageEncoder(vision_channels, image_feature_dim, vision_patch_size)
            elif vision_backbone == "resnet18":
                self.image_encoder = ResNet18ImageEncoder(image_feature_dim, pretrained_backbone_weights)
            else:
                raise ValueError(
                    f"vision_backbone={vision_backbone!r} is not supported; use 'conv' or 'resnet18'."
                )
            self.camera_embedding = nn.Parameter(torch.zeros(len(self.camera_keys), image_feature_dim))
        per_step = (state_dim if state_key else 0) + sum(self.extra_state_keys.values())
        per_step += len(self.camera_keys) * image_feature_dim
        self.output_dim = per_step * n_obs_steps

    def forward(self, observations: dict[str, Tensor]) -> Tensor:
        parts: list[Tensor] = []
        vector_keys = ([self.state_key] if self.state_key else []) + list(self.extra_state_keys)
        for key in vector_keys:
            parts.append(observations[key].flatten(1))  # (batch, n_obs_steps * dim)
        if self.image_encoder is not None:
            images = torch.stack([observations[key] for key in self.camera_keys], dim=2)
            batch, steps, cameras = images.shape[:3]
            images = images.flatten(0, 2)
            if tuple(images.shape[-2:]) != self.image_size:
                images = F.interpolate(images, size=self.image_size, mode="bilinear", antialias=True)
            features = self.image_encoder(images).unflatten(0, (batch, steps, cameras))
            parts.append((features + self.camera_embedding).flatten(1))
        return torch.cat(parts, dim=-1)
