"""Load a trained CoDiG policy and look inside the composition (Eq. 14).

    python examples/compose_in_python.py outputs/train/box_close_codig/checkpoints/last/pretrained_model

Prints the prior's provenance, then samples one action chunk with guidance scales w = 0 (the
motion prior alone), 1 (CoDiG, the paper's composition) and 2, from the same noise.
"""

import sys

import torch
from lerobot.policies.factory import make_pre_post_processors

from lerobot_policy_codig.codig_guidance.modeling_codig_guidance import CoDiGPolicy

checkpoint = sys.argv[1]
policy = CoDiGPolicy.from_pretrained(checkpoint)  # works offline, without the prior's folder
print(
    "prior:",
    policy.config.prior_config["type"],
    "from",
    policy.config.motion_prior_path,
    "commit",
    policy.config.motion_prior_commit,
)
preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=checkpoint)

# A stand-in observation with the policy's input shapes (use a real env observation in practice).
observation = {key: torch.rand(1, *feature.shape) for key, feature in policy.config.input_features.items()}
batch = preprocessor(observation)
noise = torch.randn(
    1,
    policy.config.horizon,
    policy.config.action_feature.shape[0],
    generator=torch.Generator().manual_seed(0),
)
for scale in (0.0, 1.0, 2.0):
    policy.model.guidance_scale = scale
    policy.reset()
    torch.manual_seed(0)
    chunk = postprocessor(policy.predict_action_chunk(batch, noise=noise))
    print(f"w={scale}: first action {chunk[0, 0].tolist()}")
