# sonarfollow — domain randomisation for training (a partial YAML over default.yaml).
# Each episode draws its world from these ranges (seeded from the episode seed); they span what
# we do not know about the real robot, floor and sensors. Provenance per range:
# [published] a figure from the literature / datasheets, [estimate] our judgement of the spread.
# `configs/train/ppo.yaml` trains on this by default; the nominal suite evaluates on default.yaml
# (randomisation off, deterministic); `sonarfollow evaluate --robustness` on this.
randomization:
  enabled: true
  ranges:
    mass_frac: 0.2                  # [estimate] ±20 %: battery choice, payload
    traction_frac: 0.15             # [published] μ_t 0.64–0.86: 6–9 m/s² on indoor floors (SPEC §6); μ_l and μ_rolling follow it
    friction_frac: 0.1              # [estimate] ±10 % μ_lateral and μ_rolling around the traction draw (the same rubber on the same floor)
    motor_constant_frac: 0.08       # [estimate] ±8 % k_t = k_e per side, drawn per side: motors never match
    resistance_frac: 0.15           # [estimate] ±15 % armature resistance per side (winding, temperature)
    gearbox_friction_frac: 0.5      # [estimate] ±50 % gearbox stiction
    rotor_inertia_frac: 0.5         # [estimate] ±50 % armature inertia
    battery_v: [10.5, 12.6]         # [published] a 3S pack from nearly flat to full (12 V class); 7.4 V / 14.8 V builds: set motor.battery_v
    battery_internal_resistance_ohm: [0.05, 0.4]  # [estimate] pack + wiring + bridge, fresh to tired
    deadband_duty: [0.0, 0.06]      # [estimate] driver minimum pulse
    coast_prob: 0.3                 # [estimate] odds the driver coasts at zero duty instead of braking
    actuation_delay_s: [0.0, 0.015] # [estimate] latency jitter: the command reaches the motors 0–1 physics steps late
    beam_width_frac: 0.2            # [published] module-to-module and target spread of the beam (±9–10° → ±8–12°)
    max_incidence_deg: [12.0, 25.0] # [published] acoustic-mirror limit: ~10–25° in the literature
    corner_echo_range_m: [1.0, 1.8] # [published] small targets are seen out to ~1.5 m (SPEC §2): ±0.5 m around it
    sonar_noise_std_m: [0.002, 0.01]  # [estimate]
    mount_yaw_deg: 3.0              # [estimate] ±3° mounting error, per module
    mount_offset_m: 0.01            # [estimate] ±1 cm
    temperature_c: [0.0, 35.0]      # [estimate] indoor air
