#!/usr/bin/env bash
# CoDiG in three commands on MetaWorld box-close: collect demos, train the motion prior on the
# motion-only demos, train the vision guidance against it, evaluate. Run from the repository root
# after `source scripts/setup_env.sh` (or with lerobot-codig installed in your environment).
set -euo pipefail
export HF_HUB_OFFLINE=1 MUJOCO_GL=egl

codig-collect-metaworld --task box-close-v3 --mode both --only-successful \
  --episodes 10 --root data/box_close_visual --repo-id local/box_close_visual \
  --motion-episodes 50 --motion-root data/box_close_motion --motion-repo-id local/box_close_motion

lerobot-train --config_path=configs/codig_motion_metaworld.json
lerobot-train --config_path=configs/codig_guidance_metaworld.json

lerobot-eval --policy.path=outputs/train/box_close_codig/checkpoints/last/pretrained_model \
  --env.type=metaworld_fast --env.task=box-close-v3 --env.episode_length=200 \
  --eval.n_episodes=10 --eval.batch_size=10 --seed=1000 --policy.device=cpu \
  --policy.noise_scheduler_type=DDIM --policy.num_inference_steps=10 --output_dir=outputs/eval/box_close_codig
