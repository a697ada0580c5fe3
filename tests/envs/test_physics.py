"""The SSMR dynamics against closed forms of SPEC §1/§6, the integrator's accuracy and stability."""

import math

import numpy as np
import pytest

from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.motor import Drive
from sonarfollow.envs.robot import G
from sonarfollow.envs.world import World

QUIET = {"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}}


def _cfg(**sections):
    over = dict(QUIET)
    over.update(sections)
    return load_env_config(overrides=over)


def _world(cfg, rng=None, far_leader=True):
    w = World(cfg, rng or np.random.default_rng(0), "cruise")
    if far_leader:
        w.place_leader(500.0, 500.0)
        w.scenario.v = 0.0
    return w


def _drive_for(w, seconds, duties):
    energy = 0.0
    for _ in range(int(round(seconds / 0.06))):
        energy += w.step_period(*duties).energy_j
    return energy


def _axle_nm(cfg):
    rc = cfg.robot
    return cfg.motor.gearbox_friction_nm + rc.mu_rolling * rc.wheel_radius_m * rc.mass_kg * G / 2


def _speed_for_torque(drive: Drive, side: int, duty: float, torque: float, vt: float) -> float:
    """Wheel speed at which the side's motor (brake mode) gives ``torque`` at terminal voltage vt."""
    i = torque / drive.torque_per_amp[side]
    return (duty * vt - drive.resistance_ohm[side] * i) / drive.emf[side]


def test_straight_line_speed_matches_motor_axle_friction_and_battery_sag(quiet_cfg):
    duty = 0.8
    w = _world(quiet_cfg)
    _drive_for(w, 4.0, (duty, duty))
    vx, vy, om = w.body_velocity()
    d = w.drive
    tau = _axle_nm(quiet_cfg)  # steady: each motor holds its axle's Coulomb torque
    i = tau / d.torque_per_amp[0]
    vt = d.battery_v - d.battery_r_ohm * 2 * duty * i
    v = _speed_for_torque(d, 0, duty, tau, vt) * quiet_cfg.robot.wheel_radius_m
    assert vx == pytest.approx(v, rel=1e-6)
    assert abs(vy) < 1e-9 and abs(om) < 1e-9
    rpm = d.battery_v / d.emf[0] * 60 / (2 * math.pi)
    assert 150 <= rpm <= 200  # SPEC: 150–200 rpm no-load at the wheel


def _turn_threshold_torque(cfg):
    rc = cfg.robot
    a, b, c, r = rc.cg_to_rear_axle_m, rc.cg_to_front_axle_m, rc.half_track_m, rc.wheel_radius_m
    moment = rc.mu_lateral * rc.mass_kg * G * 2 * a * b / (a + b)  # lateral Coulomb moment
    return _axle_nm(cfg) + moment * r / (2 * c)  # per-side motor torque that reaches it


def test_turn_in_place_matches_the_coulomb_moment_balance(quiet_cfg):
    duty = 0.6
    w = _world(quiet_cfg)
    _drive_for(w, 3.0, (-duty, duty))
    vx, vy, om = w.body_velocity()
    x, y, _ = w.follower_pose()
    # a = b: spins about the centre (what the first steps' friction solve leaves: < 0.1 mm)
    assert abs(vx) < 1e-4 and abs(vy) < 1e-4 and math.hypot(x, y) < 1e-4
    d, rc = w.drive, quiet_cfg.robot
    tau = _turn_threshold_torque(quiet_cfg)  # sliding: the moment is at its Coulomb value
    vt = d.battery_v - d.battery_r_ohm * 2 * duty * tau / d.torque_per_amp[1]
    wheel = _speed_for_torque(d, 1, duty, tau, vt)
    assert om == pytest.approx(wheel * rc.wheel_radius_m / rc.half_track_m, rel=1e-6)


def test_no_yaw_below_the_turning_threshold_and_yaw_above_it(quiet_cfg):
    """A skid-steer does not start to turn until the drive moment exceeds μ_l·m·g·2ab/(a+b)."""
    d = Drive.from_config(quiet_cfg.motor)
    tau = _turn_threshold_torque(quiet_cfg)
    i = tau / d.torque_per_amp[0]
    duty = 0.0
    for _ in range(50):  # at rest: i = duty·V_t / R, V_t = V_oc − R_b·2·duty·i
        duty = d.resistance_ohm[0] * i / (d.battery_v - d.battery_r_ohm * 2 * duty * i)
    for k, turns in ((0.97, False), (1.03, True)):
        w = _world(quiet_cfg)
        _drive_for(w, 2.0, (-k * duty, k * duty))
        om = w.body_velocity()[2]
        if turns:
            assert om > 0.05
        else:  # held by static friction (what the first steps' solve leaves is < 0.03°)
            assert abs(om) < 1e-12 and abs(w.follower_pose()[2]) < 5e-4


def test_traction_limit_caps_acceleration_and_the_wheels_spin():
    cfg = _cfg(robot={"mu_traction": 0.3})
    w = _world(cfg)
    w.step_period(1.0, 1.0)
    vx = w.body_velocity()[0]
    t = 0.06
    assert vx == pytest.approx(0.3 * G * t, rel=1e-9)  # sliding traction: exactly μ_t·g
    s = w.robot.state
    assert s.wl * cfg.robot.wheel_radius_m > 2 * vx and s.wl == s.wr  # wheels spin ahead of the ground


def test_launch_acceleration_includes_wheel_and_rotor_inertia():
    cfg = _cfg(robot={"mu_traction": 2.0, "friction_iterations": 50})
    w = _world(cfg)
    vx, _ = w.robot.step(0.0, 0.0, 0.0, 1.0, 1.0, 0.001)  # one short step at the current limit
    d, rc, p = w.drive, cfg.robot, w.robot.params
    tau = d.torque_per_amp[0] * cfg.motor.current_limit_a - _axle_nm(cfg)
    j_side = 2 * rc.wheel_inertia_kg_m2 + cfg.motor.rotor_inertia_kg_m2 * cfg.motor.gear_ratio**2
    assert p.j_side == pytest.approx(j_side)
    r = rc.wheel_radius_m
    accel = 2 * tau / r / (rc.mass_kg + 2 * j_side / r**2)
    assert vx[0] / 0.001 == pytest.approx(accel, rel=1e-6)


def _stop_distance(cfg, v0_duty=0.8):
    w = _world(cfg)
    _drive_for(w, 3.0, (v0_duty, v0_duty))
    v0, x0 = w.body_velocity()[0], w.follower_pose()[0]
    _drive_for(w, 4.0, (0.0, 0.0))
    return v0, w.follower_pose()[0] - x0, w


def test_brake_stops_short_and_coast_rolls_out_on_rolling_resistance():
    v0, d_brake, _ = _stop_distance(_cfg())
    cfg = _cfg(motor={"zero_duty": "coast"})
    v0c, d_coast, w = _stop_distance(cfg)
    assert v0c == pytest.approx(v0)
    assert d_brake < 0.05
    rc, r = cfg.robot, cfg.robot.wheel_radius_m
    m_eff = rc.mass_kg + 2 * w.robot.params.j_side / r**2  # wheels roll: their inertia rolls out too
    decel = 2 * _axle_nm(cfg) / r / m_eff
    assert d_coast == pytest.approx(v0**2 / (2 * decel), rel=0.03)
    assert max(map(abs, w.body_velocity())) < 1e-15  # Coulomb friction holds it once stopped


def test_deadband_and_stiction_hold_the_robot():
    cfg = _cfg()
    w = _world(cfg)
    e = _drive_for(w, 1.0, (0.019, 0.019))  # below the driver's dead-band: nothing at all
    assert e == 0.0 and w.follower_pose() == (0.0, 0.0, 0.0)
    d = w.drive
    i = _axle_nm(cfg) / d.torque_per_amp[0]
    duty_stiction = d.resistance_ohm[0] * i / d.battery_v
    _drive_for(w, 1.0, (0.97 * duty_stiction, 0.97 * duty_stiction))  # current flows, stiction holds
    assert max(map(abs, w.follower_pose())) < 1e-5  # (what the solve's tolerance leaves: < 10 µm)
    _drive_for(w, 1.0, (1.2 * duty_stiction, 1.2 * duty_stiction))
    assert w.follower_pose()[0] > 0.001


def test_mismatched_sides_veer_and_mirror():
    """Left motor constant 10 % above the right one: the left motor's no-load speed is lower,
    so at 70 % duty the left side lags and the rolling robot veers left (its tyres give
    sideways with the slip angle); the mirror image veers right at the same rate."""
    rates = []
    for scale in ([1.1, 0.9], [0.9, 1.1]):
        w = _world(_cfg(motor={"side_constant_scale": scale}))
        _drive_for(w, 4.0, (0.7, 0.7))
        rates.append(w.body_velocity()[2])
    assert rates[0] > 0.01
    assert rates[1] == pytest.approx(-rates[0], rel=1e-3)


def test_a_rolling_robot_turns_below_the_standing_threshold(quiet_cfg):
    """Standing, (−δ, +δ) below the threshold does not turn; rolling at (0.75, 0.45) it does
    (ω ≈ −0.30 rad/s), and with pure Coulomb lateral friction (slip angle 0) not. (At (0.8, 0.4)
    the back-driven right side now brakes with torque / η, and the moment, 1.27 N·m, passes the
    lateral friction's 1.18 N·m even with Coulomb friction: it turns at 0.05 rad/s.)"""
    w = _world(quiet_cfg)
    _drive_for(w, 3.0, (0.75, 0.45))
    assert w.body_velocity()[2] < -0.2
    w = _world(_cfg(robot={"lateral_slip_angle_rad": 0.0}))
    _drive_for(w, 3.0, (0.75, 0.45))
    assert abs(w.body_velocity()[2]) < 1e-6


def test_battery_terminal_voltage_and_currents_in_closed_form():
    cfg = load_env_config(overrides={"motor": {"battery_internal_resistance_ohm": 0.5}})
    d = Drive.from_config(cfg.motor)
    il, ir, sl, sr, vt, ib = d.currents(0.6, -0.3, 5.0, -2.0)
    e, r, rb = d.emf[0], d.resistance_ohm[0], 0.5
    # i_s = (d_s·V_t − e·Ω_s)/R, V_t = V_oc − R_b·Σ d_s·i_s
    assert il == pytest.approx((0.6 * vt - e * 5.0) / r) and ir == pytest.approx((-0.3 * vt + e * 2.0) / r)
    assert vt == pytest.approx(cfg.motor.battery_v - rb * (0.6 * il - 0.3 * ir))
    assert ib == pytest.approx(0.6 * il - 0.3 * ir) and not (sl or sr)
    c = Drive.from_config(cfg.motor, coast=True)
    assert c.currents(0.0, 0.0, 10.0, -10.0)[:2] == (0.0, 0.0)  # coasting: no current at duty 0
    assert d.currents(0.0, 0.0, 10.0, -10.0)[0] == pytest.approx(-e * 10.0 / r)  # braking current


def test_energy_is_the_battery_power_integral_against_a_fine_reference():
    energies = {}
    for dt in (0.015, 0.001):
        cfg = _cfg(timing={"physics_dt_s": dt})
        w = _world(cfg)
        energies[dt] = _drive_for(w, 3.0, (1.0, 1.0))
    assert energies[0.015] == pytest.approx(energies[0.001], rel=0.02)


def test_energy_in_steady_state_is_power_times_time(quiet_cfg):
    duty = 0.8
    w = _world(quiet_cfg)
    _drive_for(w, 4.0, (duty, duty))
    e = _drive_for(w, 1.2, (duty, duty))
    d = w.drive
    i = _axle_nm(quiet_cfg) / d.torque_per_amp[0]
    ib = 2 * duty * i
    assert e == pytest.approx((d.battery_v - d.battery_r_ohm * ib) * ib * 1.2, rel=1e-6)


def test_regeneration_counts_negative():
    cfg = _cfg(robot={"mu_traction": 2.0})
    w = _world(cfg)
    _drive_for(w, 3.0, (1.0, 1.0))
    e = w.step_period(0.1, 0.1).energy_j  # far below the speed's back-EMF: the motors generate
    assert e < 0


def test_at_rest_stays_at_rest_for_60_s(quiet_cfg):
    w = _world(quiet_cfg)
    _drive_for(w, 60.0, (0.0, 0.0))
    assert w.follower_pose() == (0.0, 0.0, 0.0)
    assert w.body_velocity() == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("duties", [(1.0, 1.0), (-1.0, 1.0), (1.0, -0.2)])
def test_full_duty_for_a_long_time_stays_bounded(quiet_cfg, duties):
    w = _world(quiet_cfg)
    _drive_for(w, 120.0, duties)
    vx, vy, om = w.body_velocity()
    vmax = w.drive.battery_v / w.drive.emf[0] * quiet_cfg.robot.wheel_radius_m
    assert all(math.isfinite(v) for v in (vx, vy, om))
    assert abs(vx) <= vmax and abs(vy) <= vmax
    assert abs(om) <= 2 * vmax / quiet_cfg.robot.half_track_m


def test_default_step_is_accurate_against_a_fine_reference():
    """The 15 ms step against a 1 ms one on a launch, a turn and a reversal."""
    poses = {}
    for dt in (0.015, 0.001):
        w = _world(_cfg(timing={"physics_dt_s": dt}))
        for k in range(70):
            w.step_period(*((0.9, 0.2) if k < 40 else (-0.6, 0.7)))
        poses[dt] = w.follower_pose()
    (x1, y1, t1), (x2, y2, t2) = poses[0.015], poses[0.001]
    assert math.hypot(x1 - x2, y1 - y2) < 0.03  # < 3 cm after ~1.5 m of driving and turning
    assert abs(t1 - t2) < 0.03


def test_friction_solve_converged_at_the_default_sweeps():
    """The default Gauss–Seidel sweeps against a fully converged solve (50 sweeps)."""
    poses = {}
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (100, 2))
    for n in (load_env_config().robot.friction_iterations, 50):
        w = _world(_cfg(robot={"friction_iterations": n}))
        for a in actions:
            w.step_period(*a)
        poses[n] = w.follower_pose()
    (x1, y1, t1), (x2, y2, t2) = poses.values()
    # (the gearbox's switch between η and 1/η is a discontinuity of the torque: 6 mrad here)
    assert math.hypot(x1 - x2, y1 - y2) < 0.005 and abs(t1 - t2) < 0.01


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


def test_step_period_runs_the_same_physics_as_step_physics(quiet_cfg):
    """step_period inlines step_physics for speed: the two give the same motion bit for bit."""
    a, b = _world(quiet_cfg), _world(quiet_cfg)
    rng = np.random.default_rng(2)
    for duties in rng.uniform(-1, 1, (40, 2)).tolist():
        ea = a.step_period(*duties).energy_j
        eb = sum(b.step_physics(*duties) for _ in range(b.substeps))
        assert a.follower_pose() == b.follower_pose() and a.body_velocity() == b.body_velocity()
        assert ea == eb


def test_actuation_delay_holds_the_old_duty_for_its_physics_steps():
    """With a 30 ms delay the new command reaches the motors after 2 of the 4 steps."""
    a = _world(_cfg(timing={"actuation_delay_s": 0.03}))
    b = _world(_cfg())
    a.step_period(0.5, 0.5)
    b.step_physics(0.0, 0.0)
    b.step_physics(0.0, 0.0)
    b.step_physics(0.5, 0.5)
    b.step_physics(0.5, 0.5)
    assert a.body_velocity() == b.body_velocity() and a.follower_pose() == b.follower_pose()
    a.step_period(-0.3, 0.8)
    for duties in ((0.5, 0.5), (0.5, 0.5), (-0.3, 0.8), (-0.3, 0.8)):
        b.step_physics(*duties)
    assert a.body_velocity() == b.body_velocity()
