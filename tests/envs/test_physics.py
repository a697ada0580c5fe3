"""The SSMR dynamics against closed forms of SPEC §1, and the integrator's stability."""

import math

import numpy as np
import pytest

from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.robot import G
from sonarfollow.envs.world import World


def _world(cfg, rng, far_leader=True):
    w = World(cfg, rng, "cruise")
    if far_leader:
        w.place_leader(500.0, 500.0)
        w.scenario.v = 0.0
    return w


def _sgn(k, v):
    return 2 / math.pi * math.atan(k * v)


def test_straight_line_speed_matches_motor_and_friction_balance(quiet_cfg, rng):
    duty = 0.8
    w = _world(quiet_cfg, rng)
    for _ in range(int(3.0 / 0.06)):
        w.step_period(duty, duty)
    vx, vy, om = w.body_velocity()
    rc, m = quiet_cfg.robot, w.motor
    # steady state: 2 sides · τ/r = μ_s m g ŝgn(v), τ = k_i (dV − k_e ω)/R  (solve by fixed point)
    v = 0.5
    for _ in range(50):
        tau = rc.mu_rolling * rc.mass_kg * G * _sgn(rc.friction_smoothing_s_per_m, v) * rc.wheel_radius_m / 2
        v = (duty * m.battery_v - m.resistance_ohm * tau / m.torque_per_amp) / m.emf_per_wheel_rad_s * rc.wheel_radius_m
    assert vx == pytest.approx(v, rel=1e-6)
    assert abs(vy) < 1e-9 and abs(om) < 1e-9
    # the no-load speed bound of the kinematics (SPEC: 150–200 rpm at the wheel)
    rpm = m.no_load_speed_rad_s * 60 / (2 * math.pi)
    assert 150 <= rpm <= 200
    x, y, th = w.follower_pose()
    assert abs(y) < 1e-9 and abs(th) < 1e-9


def test_turn_in_place_matches_moment_balance(quiet_cfg, rng):
    duty = 0.6
    w = _world(quiet_cfg, rng)
    for _ in range(int(3.0 / 0.06)):
        w.step_period(-duty, duty)
    vx, vy, om = w.body_velocity()
    x, y, _ = w.follower_pose()
    assert abs(vx) < 1e-9 and abs(vy) < 1e-9
    assert math.hypot(x, y) < 1e-9  # symmetric (a = b): the ICR is the centre
    rc, m, k = quiet_cfg.robot, w.motor, quiet_cfg.robot.friction_smoothing_s_per_m
    a, b, c, r = rc.cg_to_rear_axle_m, rc.cg_to_front_axle_m, rc.half_track_m, rc.wheel_radius_m
    mg = rc.mass_kg * G
    n_r, n_f = b / (2 * (a + b)) * mg, a / (2 * (a + b)) * mg
    wz = 1.0
    for _ in range(100):  # 2c·τ/r = Σ lateral + rolling resistive moment
        resist = (2 * a * rc.mu_lateral * n_r * _sgn(k, a * wz) + 2 * b * rc.mu_lateral * n_f * _sgn(k, b * wz)
                  + c * rc.mu_rolling * mg * _sgn(k, c * wz))
        tau = resist * r / (2 * c)
        wheel = (duty * m.battery_v - m.resistance_ohm * tau / m.torque_per_amp) / m.emf_per_wheel_rad_s
        wz = wheel * r / c  # ω_R = (v_x + c ω)/r with v_x = 0
    assert om == pytest.approx(wz, rel=1e-6)


def test_at_rest_stays_at_rest_for_60_s(quiet_cfg, rng):
    w = _world(quiet_cfg, rng)
    for _ in range(int(60 / 0.06)):
        w.step_period(0.0, 0.0)
    assert w.follower_pose() == (0.0, 0.0, 0.0)
    assert w.body_velocity() == (0.0, 0.0, 0.0)


def test_coasts_to_a_stop_without_oscillation(quiet_cfg, rng):
    w = _world(quiet_cfg, rng)
    for _ in range(30):
        w.step_period(1.0, 0.3)
    speeds = []
    for _ in range(100):
        w.step_period(0.0, 0.0)
        vx, vy, om = w.body_velocity()
        speeds.append(abs(vx) + abs(vy) + abs(om))
    assert speeds[-1] < 1e-3
    assert all(s2 <= s1 + 1e-12 for s1, s2 in zip(speeds, speeds[1:]))  # monotone decay


@pytest.mark.parametrize("duties", [(1.0, 1.0), (-1.0, 1.0), (1.0, -0.2)])
def test_full_duty_for_a_long_time_stays_bounded(quiet_cfg, rng, duties):
    w = _world(quiet_cfg, rng)
    for _ in range(int(120 / 0.06)):
        w.step_period(*duties)
    vx, vy, om = w.body_velocity()
    vmax = w.motor.no_load_speed_rad_s * quiet_cfg.robot.wheel_radius_m
    assert all(math.isfinite(v) for v in (vx, vy, om))
    assert abs(vx) <= vmax and abs(vy) <= vmax
    assert abs(om) <= 2 * vmax / quiet_cfg.robot.half_track_m


def test_default_step_is_accurate_against_a_fine_reference(rng):
    """The 15 ms linearly implicit step against a 1 ms one on a turning manoeuvre."""
    poses = {}
    for dt in (0.015, 0.001):
        cfg = load_env_config(overrides={"timing": {"physics_dt_s": dt}})
        w = _world(cfg, np.random.default_rng(0))
        for k in range(int(4.0 / 0.06)):
            w.step_period(0.9 if k < 40 else 0.2, 0.4)
        poses[dt] = w.follower_pose()
    (x1, y1, t1), (x2, y2, t2) = poses[0.015], poses[0.001]
    assert math.hypot(x1 - x2, y1 - y2) < 0.03  # < 3 cm after ~2 m of driving
    assert abs(t1 - t2) < 0.03


def test_stiff_friction_stable_at_large_step():
    """k_s ten times the default at a 30 ms step: an explicit step would diverge here."""
    cfg = load_env_config(overrides={"robot": {"friction_smoothing_s_per_m": 1000.0},
                                     "timing": {"physics_dt_s": 0.03}})
    w = _world(cfg, np.random.default_rng(0))
    for _ in range(200):
        w.step_period(-0.7, 0.9)
    assert all(math.isfinite(v) and abs(v) < 20 for v in w.body_velocity())


def test_gap_is_the_distance_to_the_leader_hull_as_pymunk_measures_it(quiet_cfg):
    """The analytic box distance behind the reward and the metrics equals pymunk's query,
    outside the hull (positive), inside it (negative) and at any leader heading."""
    rng = np.random.default_rng(3)
    w = World(quiet_cfg, rng, "cruise")
    for _ in range(300):
        w.place_leader(*rng.uniform(-1.0, 1.0, 2), rng.uniform(-math.pi, math.pi))
        gap, bearing = w.gap_and_bearing()
        bx, by = w.bumper_point()
        assert gap == pytest.approx(w.leader_shape.point_query((bx, by)).distance, abs=1e-12)
        lx, ly, _ = w.leader_pose()
        assert bearing == pytest.approx(math.remainder(math.atan2(ly - by, lx - bx) - w.body.angle, 2 * math.pi),
                                        abs=1e-12)
