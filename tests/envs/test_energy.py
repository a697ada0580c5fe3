"""The drive conserves energy: what the battery gives is the kinetic energy plus every loss
(friction, armature heat, the gearbox's 1 − η in whichever direction power flows through it),
over brake and coast stops, a reversal, a spin, a launch and random driving (tests/envs/energy.py
has the audit). Measured with a fine step (0.25 ms), where the integrator's own error is small:
the model is what is tested, not the step size."""

import numpy as np
import pytest

from sonarfollow.envs import robot
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.motor import Drive
from tests.envs.energy import audit, top_speed_state

H = 0.00025


def _params(overrides=None):
    cfg = load_env_config(overrides=overrides)
    return robot.make_params(cfg.robot, Drive.from_config(cfg.motor)), cfg


def _top_speed_state(p, h=H):
    return top_speed_state(p, h)


def _n(s, h=H):
    return int(round(s / h))


DRIVES = {
    "brake stop from top speed": (None, [(0.0, 0.0, _n(1.0))], True),
    "coast stop from top speed": ({"motor": {"zero_duty": "coast"}}, [(0.0, 0.0, _n(3.0))], True),
    "full reverse at top speed": (None, [(-1.0, -1.0, _n(1.0))], True),
    "spin in place": (None, [(1.0, -1.0, _n(1.5)), (0.0, 0.0, _n(0.5))], False),
    "launch": (None, [(1.0, 1.0, _n(1.0))], False),
    "random driving": (None, [(float(a), float(b), _n(0.06))
                              for a, b in np.random.default_rng(0).uniform(-1, 1, (60, 2))], False),
}
WEAK = {"motor": {"side_constant_scale": [1.1, 0.9], "side_resistance_scale": [0.9, 1.15], "battery_v": 10.5,
                  "battery_internal_resistance_ohm": 0.4}}


@pytest.mark.parametrize("name", DRIVES)
def test_the_battery_pays_for_the_kinetic_energy_and_every_loss(name):
    overrides, plan, from_top = DRIVES[name]
    p, cfg = _params(overrides)
    a = audit(p, plan, H, q0=_top_speed_state(p) if from_top else (0.0,) * 5, eta=cfg.motor.efficiency)
    assert a.friction_j >= 0.0 and a.armature_j >= 0.0 and a.gearbox_j >= 0.0, a
    assert abs(a.created_frac) <= 0.005, f"{name}: {a.created_j:+.4f} J created, {100 * a.created_frac:+.2f} % of KE"


def test_mismatched_motors_and_a_weak_battery_conserve_energy_too():
    """Little kinetic energy for much battery energy (0.23 J for 28 J): the integrator's error
    (first order in h: 5.9, 2.3, 1.0, 0.5 % at 1, 0.5, 0.25, 0.125 ms) needs a finer step to
    stay under 0.5 %; a leak in the model would not shrink with h."""
    p, cfg = _params(WEAK)
    h = 0.0001
    plan = [(float(a), float(b), _n(0.06, h)) for a, b in np.random.default_rng(1).uniform(-1, 1, (30, 2))]
    a = audit(p, plan, h, eta=cfg.motor.efficiency)
    assert abs(a.created_frac) <= 0.005, f"{a.created_j:+.5f} J created, {100 * a.created_frac:+.2f} % of KE"


def test_a_braking_motor_takes_from_the_wheels_what_it_dissipates():
    """Back-driven, the gearbox divides by η: in a brake stop the armatures' heat and the
    gearbox's loss come out of the kinetic energy (with η on both sides they dissipated 0.73 J
    of 0.88 J while the wheels gave 0.58 J)."""
    p, cfg = _params()
    a = audit(p, [(0.0, 0.0, _n(1.0))], H, q0=_top_speed_state(p), eta=cfg.motor.efficiency)
    assert a.kinetic_end_j < 1e-6 and a.battery_j == 0.0
    assert a.armature_j + a.gearbox_j + a.friction_j == pytest.approx(a.kinetic_start_j, rel=0.005)


def test_brake_and_coast_stops_match_an_independent_integration():
    """From the top speed (0.7185 m/s): the brake stop and the coast-down of the issue's RK4
    integration of SPEC §1 with the gearbox's efficiency on the power flow (36.6 mm, 324 mm)."""
    for mode, want_mm, tol_mm in (("brake", 36.6, 1.0), ("coast", 324.0, 3.0)):
        p, _ = _params({"motor": {"zero_duty": mode}})
        q = _top_speed_state(p, 0.001)
        assert q[0] == pytest.approx(0.7185, abs=5e-4)
        core = robot.PyCore(p)
        core.set_state(q[3], q[4], (0.0,) * 6)
        core.hold(0.0, 0.0, 0.001)
        v, x = q[:3], 0.0
        for _ in range(5000):
            nv = core.step(*v)[:3]
            x += 0.0005 * (v[0] + nv[0])
            v = nv
        assert 1000 * x == pytest.approx(want_mm, abs=tol_mm), mode


def test_a_current_limited_side_draws_what_its_motor_takes():
    """At stall with the current limit clipping, the battery gives (R·i + E)·i per side (the
    driver chops the duty down), not duty·V·i_max: 40 W at 2 A into 5 Ω, two sides, not 48."""
    p, cfg = _params()
    il, ir, sl, sr, vt, ib = p.drive.currents(1.0, 1.0, 0.0, 0.0)
    assert sl and sr and il == ir == cfg.motor.current_limit_a
    assert vt * ib == pytest.approx(2 * cfg.motor.resistance_ohm * il * il, rel=1e-12)
    # one side clipped, the other free: the terminal power is still each motor's own
    il, ir, sl, sr, vt, ib = p.drive.currents(1.0, 0.3, 0.0, 10.0)
    free = (0.3 * vt - p.drive.emf[1] * 10.0) / p.drive.resistance_ohm[1]
    assert sl and not sr and ir == pytest.approx(free, rel=1e-12)
    assert vt * ib == pytest.approx(p.drive.resistance_ohm[0] * il * il + 0.3 * vt * ir, rel=1e-12)
    assert vt == pytest.approx(cfg.motor.battery_v - cfg.motor.battery_internal_resistance_ohm * ib, rel=1e-12)
