train:
  schema_version: 2
  seed: 4
  total_timesteps: 3000000
  n_envs: 8
  vec_env: batched
  env_config: configs/env/randomized.yaml
  env_overrides:
    randomization:
      nominal_prob: 0.25
  nominal_ramp_steps: 1500000
  policy:
    actor:
    - 16
    - 16
    critic:
    - 64
    - 64
    log_std_init: -1.5
    asymmetric: true
  ppo:
    learning_rate: 3.0e-05
    learning_rate_final: null
    n_steps: 512
    batch_size: 512
    n_epochs: 5
    gamma: 0.98
    gae_lambda: 0.95
    clip_range: 0.1
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    target_kl: null
  behaviour_cloning:
    enabled: true
    episodes: 28
    epochs: 40
    learning_rate: 0.002
    dagger_iterations: 5
    critic_warmup_steps: 100000
  eval:
    interval_steps: 100000
    seeds: 6
    final_seeds: 20
    finalists: 4
    finalist_seeds: 20
  checkpoint_interval_steps: 100000
env:
  schema_version: 2
  robot:
    mass_kg: 2.5
    length_m: 0.3
    width_m: 0.24
    wheel_radius_m: 0.04
    half_track_m: 0.085
    cg_to_rear_axle_m: 0.08
    cg_to_front_axle_m: 0.08
    wheel_inertia_kg_m2: 4.0e-05
    mu_rolling: 0.05
    mu_lateral: 0.6
    mu_traction: 0.75
    lateral_slip_angle_rad: 0.1
    friction_iterations: 2
  motor:
    battery_v: 12.0
    battery_internal_resistance_ohm: 0.15
    gear_ratio: 36.0
    torque_constant_nm_per_a: 0.01768
    back_emf_v_s_per_rad: 0.01768
    resistance_ohm: 5.0
    current_limit_a: 2.0
    efficiency: 0.8
    rotor_inertia_kg_m2: 5.0e-07
    gearbox_friction_nm: 0.03
    deadband_duty: 0.02
    zero_duty: brake
    side_constant_scale:
    - 1.0
    - 1.0
    side_resistance_scale:
    - 1.0
    - 1.0
  sonar:
    baseline_m: 0.104
    mount_x_m: 0.15
    mount_yaw_deg: 0.0
    cone_deg: 15.0
    n_rays: 5
    beam_half_width_deg:
    - - 0.15
      - 20.0
    - - 0.45
      - 9.5
    - - 1.45
      - 9.5
    - - 2.6
      - 2.6
    corner_echo_range_m: 1.0
    noise_edge_gain: 2.0
    dropout_edge_gain: 14.0
    min_range_m: 0.02
    max_range_m: 4.0
    noise_std_m: 0.003
    dropout_prob: 0.01
    max_incidence_deg: 20.0
    fire_together: false
    temperature_c: 20.0
    echo_tick_us: 4
    us_per_cm: 58.0
  timing:
    control_period_s: 0.06
    physics_dt_s: 0.015
    actuation_delay_s: 0.0
  leader:
    length_m: 0.3
    width_m: 0.24
    start_gap_m: 0.7
    start_lateral_jitter_m: 0.05
    start_heading_jitter_deg: 5.0
    max_speed_m_s: 0.7
  world:
    arena_half_size_m: null
    obstacles: []
  reward:
    safety_distance_m: 0.5
    band_m: 0.05
    gap_scale_m: 0.5
    gap: 1.0
    in_band: 0.5
    bearing: 0.3
    collision: 20.0
    lost: 0.5
    effort: 0.05
    search: 0.3
    search_speed_m_s: 0.25
    search_max_yaw_rate_rad_s: 0.5
  observation:
    history: 3
    features:
    - ranges
    - prev_duty
    - since_echo
    - last_range
    echo_memory_periods: 50
  randomization:
    enabled: true
    ranges:
      mass_frac: 0.2
      friction_frac: 0.3
      traction_frac: 0.15
      motor_constant_frac: 0.08
      resistance_frac: 0.15
      gearbox_friction_frac: 0.5
      rotor_inertia_frac: 0.5
      battery_v:
      - 10.5
      - 12.6
      battery_internal_resistance_ohm:
      - 0.05
      - 0.4
      deadband_duty:
      - 0.0
      - 0.06
      coast_prob: 0.3
      actuation_delay_s:
      - 0.0
      - 0.015
      beam_width_frac: 0.2
      max_incidence_deg:
      - 12.0
      - 25.0
      corner_echo_range_m:
      - 0.5
      - 1.5
      sonar_noise_std_m:
      - 0.002
      - 0.01
      mount_yaw_deg: 3.0
      mount_offset_m: 0.01
      temperature_c:
      - 0.0
      - 35.0
    nominal_prob: 0.25
  episode:
    duration_s: 30.0
    scenarios:
    - cruise
    - s_curve
    - stop_and_go
    - sharp_turn
    - speed_ramp
    - absent_then_appearing
    - leaving_cones
    - room_patrol
    - room_clutter
    scenario_weights: {}
