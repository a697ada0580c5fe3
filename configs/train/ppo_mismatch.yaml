# PPO with a wider left/right motor mismatch in training (a partial YAML over ppo.yaml): k_t = k_e
# of each side drawn within ±15 % instead of randomized.yaml's ±8 %. The robustness suite keeps
# ±8 %. Why: with the sides 16 % apart (1.08 / 0.92) the default policies lose 15–35 % of
# `absent_then_appearing` episodes (none matched): the search for a leader not yet seen drives
# open loop. `sonarfollow train --config configs/train/ppo_mismatch.yaml --seeds 0,1,2`
schema_version: 2
env_overrides:
  randomization: {ranges: {motor_constant_frac: 0.15}}
