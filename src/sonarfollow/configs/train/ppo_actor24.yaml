# PPO with a 24 x 24 actor (a partial YAML over ppo.yaml): 12 -> 24 -> 24 -> 2, 912 MACs,
# 11,741 cycles an inference on the Uno (16 x 16: 6,994), within the flash and SRAM goals.
# `sonarfollow train --config configs/train/ppo_actor24.yaml --seeds 0,1,2`: compared with the
# default's five seeds on validation seeds (README, Train: "The actor's size"), the same score in
# both worlds (0.441 against 0.444), so not the default.
schema_version: 2
policy:
  actor: [24, 24]
