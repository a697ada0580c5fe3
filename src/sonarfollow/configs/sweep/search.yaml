# A search over the reward's search term, the scenario odds and PPO's learning rate.
# `sonarfollow sweep --config configs/sweep/search.yaml [--storage postgresql://...]`;
# every worker on every machine runs the same command against the same --storage.
study: null                  # the study's name (null: this file's stem, "search")
trials: 16                   # finished (complete or pruned) trials wanted
seed: 0                      # the sampler's seed (with each trial's number: workers draw apart)
train_config: configs/train/ppo.yaml   # what every trial starts from
env_config: null             # partial env YAML the trials start from (null: the training config's)
budget_steps: 300000         # total_timesteps of each trial
overrides:                   # training keys fixed for every trial
  eval: {interval_steps: 50000}
  checkpoint_interval_steps: 50000
objective:
  metric: score              # score (train's model-selection score) | track_err_median_m | in_beam_rms_m | in_band | dduty | energy_j
  seeds: null                # validation seeds per scenario (null: the training config's eval.seeds)
sampler: {kind: tpe, startup_trials: 6}
pruner: {kind: median, startup_trials: 4, warmup_steps: 100000}
workers: {heartbeat_s: 10, grace_s: 60, max_retries: 2}
final_report: true           # each trial's full-suite report (held-out seeds)
space:                       # any training key (ppo.learning_rate) or env key (env.reward.search)
  ppo.learning_rate: {low: 1.0e-5, high: 1.0e-4, log: true}
  env.reward.search: {low: 0.1, high: 0.6}
  env.reward.search_speed_m_s: {low: 0.15, high: 0.35, step: 0.05}
  env.episode.scenario_weights.absent_then_appearing: {choices: [1.0, 2.0, 3.0]}
