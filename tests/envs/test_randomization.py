"""Domain randomisation: draws within the documented ranges, spanning what matters (speed and
turn rate at a given duty), off in the nominal world."""

import math
from pathlib import Path

import numpy as np

from sonarfollow.envs.config import CONFIG_DIR, load_env_config
from sonarfollow.envs.world import World, draw_randomization

RANDOMIZED = CONFIG_DIR / "env" / "randomized.yaml"


def test_nominal_world_is_not_randomised_and_training_is():
    import yaml

    nominal = load_env_config()
    assert not nominal.randomization.enabled
    assert draw_randomization(nominal, np.random.default_rng(0)) == draw_randomization(nominal, np.random.default_rng(1))
    train = yaml.safe_load((CONFIG_DIR / "train" / "ppo.yaml").read_text())
    assert Path(train["env_config"]).name == "randomized.yaml"
    assert load_env_config(RANDOMIZED).randomization.enabled


def test_draws_stay_within_the_documented_ranges():
    cfg = load_env_config(RANDOMIZED)
    r = cfg.randomization.ranges
    for seed in range(200):
        p = draw_randomization(cfg, np.random.default_rng(seed))
        assert abs(p.mass_scale - 1) <= r.mass_frac and abs(p.traction_scale - 1) <= r.traction_frac
        assert all(abs(k - 1) <= r.motor_constant_frac for k in p.motor_constant_scale)
        assert r.battery_v[0] <= p.battery_v <= r.battery_v[1]
        assert r.max_incidence_deg[0] <= p.max_incidence_deg <= r.max_incidence_deg[1]
        assert all(abs(y) <= math.radians(r.mount_yaw_deg) for y in p.mount_yaw_rad)


def test_the_nominal_mix_runs_that_share_of_episodes_in_the_nominal_world():
    cfg = load_env_config(RANDOMIZED)
    nominal = draw_randomization(load_env_config(), np.random.default_rng(0))
    mixed = load_env_config(RANDOMIZED, {"randomization": {"nominal_prob": 0.25}})
    draws = [draw_randomization(mixed, np.random.default_rng(seed)) for seed in range(400)]
    plain = [d for d in draws if d.nominal]
    assert 70 <= len(plain) <= 130  # 100 expected (binomial sd 8.7)
    assert all(d == nominal for d in plain)
    for seed, d in enumerate(draws):  # the others are the same draws as without the mix
        if not d.nominal:
            assert d == draw_randomization(cfg, np.random.default_rng(seed))
    seed = next(i for i, d in enumerate(draws) if d.nominal)
    assert World(mixed, np.random.default_rng(seed), "cruise")._delay_range is None  # no latency jitter either
    assert World(cfg, np.random.default_rng(seed), "cruise")._delay_range is not None
    assert all(draw_randomization(load_env_config(RANDOMIZED, {"randomization": {"nominal_prob": 1.0}}),
                                  np.random.default_rng(s)).nominal for s in range(20))


def _steady(cfg, seed, duties, seconds=3.0):
    w = World(cfg, np.random.default_rng(seed), "cruise")
    w.place_leader(500.0, 500.0)
    w.scenario.v = 0.0
    for _ in range(int(seconds / 0.06)):
        w.step_period(*duties)
    return w.body_velocity()


def test_randomisation_moves_speed_and_turn_rate_not_only_torque():
    """Issue 14: the old torque gain moved the speed at a duty by −3.4 … +2.1 % only."""
    cfg = load_env_config(RANDOMIZED, overrides={"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}})
    nominal = load_env_config(overrides={"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}})
    v0 = _steady(nominal, 0, (0.6, 0.6))[0]
    w0 = _steady(nominal, 0, (-0.5, 0.5))[2]
    speeds = np.array([_steady(cfg, s, (0.6, 0.6))[0] for s in range(12)]) / v0 - 1
    turns = np.array([_steady(cfg, s, (-0.5, 0.5))[2] for s in range(12)]) / w0 - 1
    assert speeds.min() < -0.06 and speeds.max() > 0.06
    assert turns.min() < -0.2 and turns.max() > 0.1  # (friction follows traction: a narrower spread than when drawn apart)




def test_the_env_moves_its_nominal_share_from_the_next_reset_on():
    import pytest

    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    env = SonarFollowEnv(load_env_config(RANDOMIZED, {"randomization": {"nominal_prob": 0.25}}))
    env.set_nominal_prob(1.0)
    assert all(env.reset(seed=s)[0] is not None and env.world.params.nominal for s in range(12))
    env.set_nominal_prob(0.0)
    assert sum(env.reset(seed=s)[0] is not None and env.world.params.nominal for s in range(12)) == 0
    for bad in (1.5, -0.1, math.nan):
        with pytest.raises(ValueError, match="nominal_prob must be within"):
            env.set_nominal_prob(bad)


def test_friction_follows_the_floor_and_every_randomised_robot_turns_in_place():
    """Lateral and rolling friction are drawn with the traction (the same rubber on the same
    floor), so no draw has c·μ_t ≤ μ_l·2ab/(a+b); and in 200 randomised worlds full opposite duty
    spins the robot (drawn independently, 12 of 200 did not turn)."""
    import pytest

    from sonarfollow.envs.robustness import robust_config

    cfg = robust_config(load_env_config())
    r, rc = cfg.randomization.ranges, cfg.robot
    rates = []
    for seed in range(200):
        p = draw_randomization(cfg, np.random.default_rng(seed))
        assert abs(p.friction_scale / p.traction_scale - 1) <= r.friction_frac + 1e-12
        mu_t, mu_l = rc.mu_traction * p.traction_scale, rc.mu_lateral * p.friction_scale
        assert rc.half_track_m * mu_t > mu_l * rc.cg_to_rear_axle_m  # a = b here
        w = World(cfg, np.random.default_rng(seed), "cruise")
        for _ in range(20):  # 1.2 s at full opposite duty, from rest
            w.step_period(1.0, -1.0)
        rates.append(abs(w.body.angular_velocity))
    assert min(rates) > 2.0, f"slowest spin {min(rates):.2f} rad/s"
    # a config whose friction could reach the no-turn side is refused, naming the keys
    with pytest.raises(Exception, match="cannot turn in place"):
        load_env_config(None, {"randomization": {"enabled": True, "ranges": {"friction_frac": 0.5}},
                               "robot": {"mu_lateral": 0.75}})
