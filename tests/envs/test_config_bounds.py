"""Issue 17: every physical and timing parameter bounded to what the model honours; random valid
configs and actions never crash the world, never produce NaN, never hang (Hypothesis)."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sonarfollow.envs.config import ConfigError, load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv


@pytest.mark.parametrize("overrides, key", [
    ({"robot": {"mass_kg": math.inf}}, "robot.mass_kg"),
    ({"robot": {"mass_kg": math.nan}}, "robot.mass_kg"),
    ({"robot": {"mass_kg": 1e9}}, "robot.mass_kg"),
    ({"robot": {"mass_kg": 1e-9}}, "robot.mass_kg"),
    ({"timing": {"control_period_s": 6.0}}, "timing.control_period_s"),
    ({"timing": {"physics_dt_s": 3.0}}, "timing.physics_dt_s"),
    ({"timing": {"physics_dt_s": 0.001, "control_period_s": 0.5}}, "timing"),  # 500 steps a period
    ({"timing": {"actuation_delay_s": 0.05}}, "timing"),  # more than half the 60 ms period
    ({"motor": {"battery_v": 1e6}}, "motor.battery_v"),
    ({"motor": {"zero_duty": "float"}}, "motor.zero_duty"),
    ({"motor": {"side_constant_scale": [1.0, 5.0]}}, "motor"),
    ({"sonar": {"fire_together": "yes"}}, "sonar.fire_together"),
    ({"sonar": {"fire_together": 1}}, "sonar.fire_together"),
    ({"sonar": {"beam_half_width_deg": [[1.0, 10.0], [0.5, 20.0]]}}, "sonar"),
    ({"sonar": {"max_range_m": 20.0}}, "sonar.max_range_m"),
    ({"randomization": {"enabled": "true"}}, "randomization.enabled"),
    ({"randomization": {"ranges": {"battery_v": [14.0, 10.0]}}}, "randomization.ranges"),
    ({"observation": {"include_prev_action": "no"}}, "observation.include_prev_action"),
    ({"world": {"obstacles": [{"x_m": 1.0, "y_m": math.inf, "width_m": 1.0, "height_m": 1.0}]}}, "obstacles.0.y_m"),
    ({"reward": {"gap": math.inf}}, "reward.gap"),
])
def test_impossible_values_are_refused_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_env_config(overrides=overrides)


def test_yaml_inf_mass_is_refused_before_chipmunk_sees_it(tmp_path):
    p = tmp_path / "inf.yaml"
    p.write_text("robot:\n  mass_kg: .inf\n")
    with pytest.raises(ConfigError, match="robot.mass_kg"):
        SonarFollowEnv(str(p))


def _between(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


configs = st.fixed_dictionaries({
    "robot": st.fixed_dictionaries({
        "mass_kg": _between(0.2, 20.0),
        "wheel_radius_m": _between(0.01, 0.25),
        "wheel_inertia_kg_m2": _between(1e-6, 0.05),
        "mu_rolling": _between(0.0, 0.1),
        "mu_lateral": _between(0.2, 2.0),
        "mu_traction": _between(0.01, 2.0),
        "friction_iterations": st.integers(1, 50),
    }),
    "motor": st.fixed_dictionaries({
        "battery_v": _between(1.0, 50.0),
        "battery_internal_resistance_ohm": _between(0.0, 5.0),
        "gear_ratio": _between(1.0, 1000.0),
        "torque_constant_nm_per_a": _between(1e-4, 1.0),
        "back_emf_v_s_per_rad": _between(1e-4, 1.0),
        "resistance_ohm": _between(0.01, 100.0),
        "current_limit_a": _between(0.01, 50.0),
        "rotor_inertia_kg_m2": _between(0.0, 1e-3),
        "gearbox_friction_nm": _between(0.0, 5.0),
        "deadband_duty": _between(0.0, 0.5),
        "zero_duty": st.sampled_from(["brake", "coast"]),
        "side_constant_scale": st.tuples(_between(0.5, 2.0), _between(0.5, 2.0)),
    }),
    "timing": st.sampled_from([{"control_period_s": 0.06, "physics_dt_s": 0.03},
                               {"control_period_s": 0.06, "physics_dt_s": 0.005},
                               {"control_period_s": 0.1, "physics_dt_s": 0.05, "actuation_delay_s": 0.05},
                               {"control_period_s": 0.24, "physics_dt_s": 0.012, "actuation_delay_s": 0.03}]),
    "sonar": st.fixed_dictionaries({
        "max_incidence_deg": _between(1.0, 90.0),
        "fire_together": st.booleans(),
        "corner_echo_range_m": _between(0.0, 4.0),
        "noise_std_m": _between(0.0, 0.5),
        "dropout_prob": _between(0.0, 1.0),
    }),
    "randomization": st.fixed_dictionaries({"enabled": st.booleans()}),
    "world": st.sampled_from([{"arena_half_size_m": None}, {"arena_half_size_m": 3.0},
                              {"obstacles": [{"x_m": 1.5, "y_m": 0.3, "width_m": 0.3, "height_m": 0.3}]}]),
    "episode": st.fixed_dictionaries({"scenarios": st.lists(st.sampled_from(
        ["cruise", "s_curve", "sharp_turn", "absent_then_appearing", "leaving_cones", "room_patrol",
         "room_clutter"]), min_size=1, max_size=2, unique=True)}),
})


@settings(max_examples=60, deadline=3000, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs, seed=st.integers(0, 2**31 - 1),
       actions=st.lists(st.tuples(_between(-1.0, 1.0), _between(-1.0, 1.0)), min_size=25, max_size=25))
@pytest.mark.slow
def test_random_valid_configs_and_actions_never_crash_nan_or_hang(cfg, seed, actions):
    if cfg["motor"]["deadband_duty"] > 0.4:
        cfg["motor"]["deadband_duty"] = 0.4
    rc = cfg["robot"]
    if cfg["randomization"]["enabled"] and rc["mu_lateral"] * 1.1 * 0.08 >= 0.085 * rc["mu_traction"]:
        rc["mu_lateral"] = 0.9 * 0.085 * rc["mu_traction"] / (1.1 * 0.08)  # randomised robots must turn in place
    env = SonarFollowEnv(load_env_config(overrides=cfg))
    obs, info = env.reset(seed=seed)
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array(a))
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        assert math.isfinite(r) and math.isfinite(info["energy_j"]) and math.isfinite(info["gap_m"])
        assert all(math.isfinite(v) for v in (*info["follower_pose"], *env.unwrapped.world.body_velocity()))
        if term or trunc:
            break
