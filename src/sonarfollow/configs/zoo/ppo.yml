# RL Baselines3 Zoo hyper-parameters for SonarFollow-v0 (pip install 'sonarfollow[zoo]'):
#   python -m rl_zoo3.train --algo ppo --env SonarFollow-v0 --gym-packages sonarfollow \
#       -conf configs/zoo/ppo.yml
# then `sonarfollow evaluate --agent logs/ppo/SonarFollow-v0_1` and
# `sonarfollow export --model logs/ppo/SonarFollow-v0_1 --out firmware/sonarfollow/src/generated`.
# The same PPO settings as configs/train/ppo.yaml (a test keeps them equal) without the
# behaviour-cloning warm start, which is this project's own (the Zoo has no such step).
SonarFollow-v0:
  n_envs: 8                     # 8 envs x 512 steps per update
  n_timesteps: 3000000
  policy: 'MlpPolicy'
  # The Uno's actor: 16x16 ReLU fits the int8 export (<= 2 x 32 ReLU) and ~16k cycles per
  # inference; the Zoo's default 64x64 tanh evaluates as a float policy but cannot be exported.
  policy_kwargs: "dict(net_arch=dict(pi=[16, 16], vf=[64, 64]), activation_fn=nn.ReLU, log_std_init=-1.5)"
  # Observations are already in [0, 1] (range / max range, previous duty): no VecNormalize needed.
  # With `normalize: true` the statistics saved beside the model are used by `sonarfollow
  # evaluate` and folded into the first layer by `sonarfollow export`.
  normalize: false
  learning_rate: 0.00003
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  gamma: 0.98                   # horizon ~50 control periods of 60 ms: ~3 s of driving
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
