# PPO with a wider left/right motor mismatch in training (a partial YAML over ppo.yaml): k_t = k_e
# of each side drawn within ±15 % instead of randomized.yaml's ±8 %; the robustness suite keeps
# ±8 %. With the sides fixed 16 % apart the default policies lose a mean 23 % of
# `absent_then_appearing` episodes (3 % matched); trained on this, five seeds lose 17 %, with less
# loss and fewer collisions on validation seeds but a worse RMS gap error and the same
# model-selection score: not the default (README, "What each uncertainty costs").
# `sonarfollow train --config configs/train/ppo_mismatch.yaml --seeds 0,1,2`
schema_version: 2
env_overrides:
  randomization: {ranges: {motor_constant_frac: 0.15}}
