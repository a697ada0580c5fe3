# sonarfollow — default world and environment configuration.
# SI units throughout. Provenance of each value: [published] datasheet / literature / source study,
# [measured] the source study's own bench data, [estimate] our choice (SPEC.md: the source gives
# equations, not numbers),
# [design] a choice of this project (timing, rewards). Override any subset with a partial YAML.

schema_version: 2                   # of this file's layout; saved configs of older versions are migrated

robot:                              # the follower, Seeed Skeleton Bot 4WD Hercules (SPEC §1, §5)
  mass_kg: 2.5                      # [estimate] chassis + battery + electronics
  length_m: 0.30                    # [estimate] chassis box, for yaw inertia and collision shape
  width_m: 0.24                     # [estimate]
  wheel_radius_m: 0.04              # [published] public Hercules builds: 0.040–0.045 m
  half_track_m: 0.085               # [published] c, public Hercules builds (SPEC §5)
  cg_to_rear_axle_m: 0.08           # [published] a, wheels at x ±0.08 m (SPEC §5)
  cg_to_front_axle_m: 0.08          # [published] b
  wheel_inertia_kg_m2: 4.0e-5       # [estimate] one 50 g RC wheel, ½·m·r²
  mu_rolling: 0.05                  # [estimate] μ_s, rolling resistance (a coasting robot rolls 156 mm from 0.5 m/s)
  mu_lateral: 0.60                  # [estimate] μ_l, lateral skid friction (rubber on floor; turning threshold μ_l·m·g·a ≈ 1.2 N·m)
  mu_traction: 0.75                 # [published] μ_t, traction limit: rubber on indoor floors gives 6–9 m/s² (SPEC §6)
  lateral_slip_angle_rad: 0.1       # [published] rubber tyres saturate their lateral force at ~5–10° slip angle
  friction_iterations: 2            # [design] Gauss–Seidel sweeps of the Coulomb impulse solve (over-relaxed; within 5 mm of a converged solve: tests)

motor:                              # one geared 12 V DC motor per side, a driver and a battery (SPEC §1, §6)
  battery_v: 12.0                   # [estimate] open-circuit pack voltage (public builds: 7.4 V or 14.8 V packs)
  battery_internal_resistance_ohm: 0.15  # [estimate] pack + wiring + bridge: the sag under load
  gear_ratio: 36.0                  # [published] 36:1 gearbox
  torque_constant_nm_per_a: 0.01768 # [estimate] k_t at the motor shaft, = k_e in SI
  back_emf_v_s_per_rad: 0.01768     # [estimate] k_e; gives 180 rpm no-load at the wheel
  resistance_ohm: 5.0               # [estimate] armature resistance (≈2.4 A stall at 12 V)
  current_limit_a: 2.0              # [estimate] motor driver current limit
  efficiency: 0.8                   # [estimate] gearbox efficiency on torque
  rotor_inertia_kg_m2: 5.0e-7       # [estimate] armature of a 25 mm motor; ×36² = 6.5e-4 kg·m² at the wheel
  gearbox_friction_nm: 0.03         # [estimate] stiction of gearbox + motor at the wheel shaft (with rolling resistance: no motion below ~4.5 % duty)
  deadband_duty: 0.02               # [estimate] the driver puts out nothing below 2 % duty
  zero_duty: brake                  # [estimate] at zero duty: brake (motor shorted) or coast (bridge off); unknown for the Hercules board
  side_constant_scale: [1.0, 1.0]   # [estimate] (left, right) factor on k_t, k_e: nominal motors match
  side_resistance_scale: [1.0, 1.0] # [estimate]

sonar:                              # two HC-SR04 modules on the front bumper (SPEC §2)
  baseline_m: 0.104                 # [measured] B: the source's own bench table implies 0.1040–0.1041 m (SPEC §2)
  mount_x_m: 0.15                   # [estimate] bumper, ahead of the centre of mass
  mount_yaw_deg: 0.0                # [design] toe-out of each module (left +, right -)
  cone_deg: 15.0                    # [published] datasheet measuring angle (controllers, rewards); not the simulated beam
  n_rays: 5                         # [design] rays of a datasheet-cone fan: only the bench's pymunk floor casts them
  beam_half_width_deg:              # [published] measured beam against a flat panel held square (SPEC §2):
    - [0.15, 20.0]                  #   ±20° at 15 cm,
    - [0.45, 9.5]                   #   ±9–10° from 45 to 145 cm,
    - [1.45, 9.5]
    - [2.60, 2.6]                   #   narrowing by 0.06°/cm beyond; [estimate] held at 2.6° to 4 m
  small_target_half_width_deg:      # [published] small targets aimed back at the sensor (a 3.3 × 3.8 cm plate) are seen
    - [0.15, 22.0]                  #   at ±20–25° out to ~1.5 m (SPEC §2: public bench tests of the HC-SR04); box corners,
    - [0.50, 22.0]                  #   the leader's wheels and edges scatter back like them, whatever their orientation
    - [1.50, 20.0]
  corner_echo_range_m: 1.5          # [published] small targets are seen out to ~1.5 m (SPEC §2)
  min_range_m: 0.02                 # [published]
  max_range_m: 4.0                  # [published]
  noise_std_m: 0.003                # [published] ~3 mm resolution, taken as 1σ noise of a square on-axis echo
  noise_edge_gain: 2.0              # [estimate] σ·(1 + 2q²): weak echoes (beam edge q→1, near the mirror limit) are noisier
  dropout_prob: 0.01                # [estimate] a return lost at random
  dropout_edge_gain: 14.0           # [estimate] odds·(1 + 14q²): 15 % of the weakest echoes are lost
  max_incidence_deg: 20.0           # [published] acoustic mirror: a smooth face echoes while its normal points back within ~10–25°
  fire_together: false              # [design] modules fired in turn (no crosstalk)
  temperature_c: 20.0               # [estimate] air temperature for the speed of sound
  echo_tick_us: 4                   # [design] firmware times the echo in 4 µs ticks (micros() resolution at 16 MHz)
  us_per_cm: 58.0                   # [published] firmware's conversion, cm = µs / 58

timing:
  control_period_s: 0.06            # [published] ≥ 60 ms HC-SR04 cycle; sensors fired 30 ms apart
  physics_dt_s: 0.015               # [design] 4 substeps per period (accuracy against a 1 ms reference: tests)
  actuation_delay_s: 0.0            # [design] the firmware applies the command at the start of the period

leader:                             # the robot being followed (SPEC §4)
  length_m: 0.30                    # [estimate] similar size to the follower
  width_m: 0.24
  start_gap_m: 0.7                  # [design] initial bumper-to-leader gap
  start_lateral_jitter_m: 0.05      # [design] seeded uniform jitter of the start
  start_heading_jitter_deg: 5.0
  max_speed_m_s: 0.70               # [design] near the nominal follower's top speed (0.7185 m/s; randomised robots: 0.59–0.80, see scenarios.py)

world:
  arena_half_size_m: null           # null: open floor; a number: square walls at ±this
  obstacles: []                     # boxes: {x_m, y_m, width_m, height_m}

reward:                             # weights of the named terms in info["rewards"]
  safety_distance_m: 0.5            # [design] d_safe, wanted bumper-to-leader gap
  band_m: 0.05                      # [design] the "within ±5 cm" band
  gap_scale_m: 0.5                  # [design] gap error at which the gap term reaches 0 (2.0 let PPO drift back to ~1.1 m: README)
  gap: 1.0                          # 1 − min(|gap − d_safe| / gap_scale_m, 1) while visible
  in_band: 0.5                      # +1 inside the band
  bearing: 0.3                      # −|bearing| / (half cone)  (capped at 1)
  collision: 20.0                   # −1 on contact (episode terminates)
  lost: 0.5                         # −1 while the leader is outside every sonar ray
  effort: 0.05                      # −mean |Δduty|
  search: 0.3                       # + speed and straightness score (see the env docstring) while nothing is visible
  search_speed_m_s: 0.25            # [design] the search speed rewarded (the S-path controller's)
  search_max_yaw_rate_rad_s: 0.5    # [design] yaw rate [rad/s] at which the search term is 0 (search straight ahead)

observation:                        # the policy's inputs, defined in sonarfollow/contract/features.py
  history: 3                        # `ranges`: the latest reading pair and the 2 before it
  features: [ranges, prev_duty, since_echo, last_range]  # input groups, in order (12 inputs)
  echo_memory_periods: 50           # `since_echo` saturates here (50 periods = 3 s)

randomization:                      # domain randomisation, seeded, off here (nominal evaluation is deterministic);
  enabled: false                    # configs/env/randomized.yaml turns it on (training does by default)
  ranges:
    mass_frac: 0.2
    friction_frac: 0.1
    traction_frac: 0.0
    motor_constant_frac: 0.0
    resistance_frac: 0.0
    gearbox_friction_frac: 0.0
    rotor_inertia_frac: 0.0
    beam_width_frac: 0.0
    max_incidence_deg: null
    corner_echo_range_m: null
    battery_v: null
    battery_internal_resistance_ohm: null
    deadband_duty: null
    coast_prob: 0.0
    actuation_delay_s: null
    sonar_noise_std_m: [0.002, 0.01]
    mount_yaw_deg: 3.0
    mount_offset_m: 0.01
    temperature_c: [0.0, 35.0]

episode:
  duration_s: 30.0
  scenarios: [cruise, s_curve, stop_and_go, sharp_turn, speed_ramp, absent_then_appearing, leaving_cones,
              room_patrol, room_clutter]   # the last two: walls and furniture at seeded positions
  scenario_weights: {}              # relative odds of a scenario at reset (1 if not named)
