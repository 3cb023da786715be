"""A conditional noise predictor eps(x_t, y, t): an observation encoder plus an action DiT.

It implements the denoiser interface of :mod:`lerobot_codig.composition`: ``encode`` runs once per
action chunk, ``predict_noise`` once per denoising step.
"""

from __future__ import annotations

from torch import Tensor, nn

from lerobot_codig.networks.dit import ActionDiT
from lerobot_codig.networks.observation_encoder import ObservationEncoder


class ConditionalDenoiser(nn.Module):
    def __init__(self, observation_encoder: ObservationEncoder, dit: ActionDiT):
        super().__init__()
        self.observation_encoder = observation_encoder
        self.dit = dit

    def encode(self, observations: dict[str, Tensor]) -> Tensor | None:
        # Everything that depends on the observations only: the encoders and the DiT's observation
        # projection, so that each denoising step runs only the timestep embedding and the blocks.
        return self.dit.project_observation(self.observation_encoder(observations))

    def predict_noise(self, noisy_actions: Tensor, timesteps: Tensor, encoding: Tensor | None) -> Tensor:
        return self.dit(noisy_actions, timesteps, encoding)
