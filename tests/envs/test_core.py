"""The compiled physics core (``envs/_core.c``) against its Python reference (``robot.PyCore``):
the same results, bit for bit (signed zeros included), on random params, states, duties and
velocities; the loader's choice, its one warning and its errors."""

import os
import dataclasses
import math
import types
import struct
import warnings

import numpy as np
import pytest

from sonarfollow.envs import core, robot
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.world import World

pytestmark = pytest.mark.core  # the compiled core against its Python reference

needs_core = pytest.mark.skipif(core.compiled is None and os.environ.get(core.CORE_ENV) != "compiled",  # make test
                                reason=f"the compiled core sonarfollow.envs._core is {core.ERROR} "
                                       "(make core builds it)")


def _bits(values) -> bytes:
    """The exact IEEE bits of a nested tuple of floats and bools (0.0 and -0.0 differ; None as 7.0)."""
    flat = []

    def walk(v):
        if isinstance(v, (tuple, list)):
            for x in v:
                walk(x)
        elif v is None:
            flat.append(7.0)
        else:
            flat.append(float(v))

    walk(values)
    return struct.pack(f"<{len(flat)}d", *flat)


def _random_params(rng: np.random.Generator, k: int) -> robot.Params:
    """Params of a randomised world (mass, friction, motors, battery, dead-band, coast drawn),
    some with more sweeps or a pure Coulomb lateral law."""
    ranges = {"mass_frac": 0.3, "friction_frac": 0.3, "traction_frac": 0.2, "motor_constant_frac": 0.1,
              "resistance_frac": 0.2, "gearbox_friction_frac": 0.5, "rotor_inertia_frac": 0.5, "battery_v": [9.0, 13.0],
              "battery_internal_resistance_ohm": [0.0, 0.5], "deadband_duty": [0.0, 0.1], "coast_prob": 0.5}
    over: dict = {"randomization": {"enabled": True, "ranges": ranges}}
    if k % 3 == 1:
        over["robot"] = {"friction_iterations": int(rng.integers(1, 12))}
    elif k % 3 == 2:
        over["robot"] = {"lateral_slip_angle_rad": 0.0}  # pure Coulomb lateral friction
    cfg = load_env_config(None, over)
    return World(cfg, np.random.default_rng(int(rng.integers(1 << 30))), "cruise").robot.params


def _duty(rng: np.random.Generator, deadband: float) -> float:
    u = rng.random()
    if u < 0.1:
        return 0.0
    if u < 0.15:
        return -0.0
    if u < 0.25:
        return float(rng.choice([deadband, -deadband, math.nextafter(deadband, 0.0)]))
    if u < 0.35:
        return float(rng.choice([1.0, -1.0]))
    return float(rng.uniform(-1.0, 1.0))


@needs_core
@pytest.mark.parametrize("case", range(24))
def test_compiled_core_is_the_python_reference_bit_for_bit(case):
    rng = np.random.default_rng(1000 + case)
    p = _random_params(rng, case)
    ref, fast = robot.PyCore(p), robot.make_compiled_core(p)
    h = float(rng.choice([0.015, 0.001, 0.005]))
    for step in range(150):
        if step == 0 or rng.random() < 0.3:  # a new duty pair (sometimes the same one again)
            dl, dr = _duty(rng, p.drive.deadband_duty), _duty(rng, p.drive.deadband_duty)
            ref.hold(dl, dr, h)
            fast.hold(dl, dr, h)
        if rng.random() < 0.1:  # a random state: wheels spinning or stalled, impulses at or past their bounds
            s = (float(rng.normal(0, 40)), float(rng.normal(0, 40)), tuple(rng.normal(0, 0.05, 6).tolist()))
            ref.set_state(*s)
            fast.set_state(*s)
        if rng.random() < 0.5:
            vel = tuple(rng.normal(0, 0.8, 3).tolist()) if rng.random() < 0.8 else (0.0, -0.0, 0.0)
            a, b = ref.step(*vel), fast.step(*vel)
        else:
            vel = (*rng.normal(0, 0.8, 2).tolist(), float(rng.uniform(-10, 10)), float(rng.normal(0, 3)))
            a, b = ref.step_world(*vel), fast.step_world(*vel)
        assert _bits(a) == _bits(b), (case, step, a, b)
        assert _bits(ref.get_state()) == _bits(fast.get_state()), (case, step)


@needs_core
def test_bound_body_steps_as_the_python_reference_through_pymunk(monkeypatch):
    """The compiled core writing the cpBody itself moves the world as the reference does."""
    cfg = load_env_config(overrides={"randomization": {"enabled": True}})
    worlds = {}
    for which in ("compiled", "python"):
        monkeypatch.setenv(core.CORE_ENV, which)
        worlds[which] = World(cfg, np.random.default_rng(9), "room_clutter")
    assert isinstance(worlds["compiled"].robot.core, core.compiled.Core)
    assert isinstance(worlds["python"].robot.core, robot.PyCore)
    assert worlds["compiled"].sonar._compiled is not None and worlds["python"].sonar._compiled is None
    rng = np.random.default_rng(4)
    for duties in rng.uniform(-1, 1, (60, 2)).tolist():
        a, b = (w.step_period(*duties) for w in worlds.values())
        assert a == b
        fa, fb = (w for w in worlds.values())
        assert _bits((fa.follower_pose(), fa.body_velocity(), fa.robot.state[:2])) == \
            _bits((fb.follower_pose(), fb.body_velocity(), fb.robot.state[:2]))
        assert fa.body.force == fb.body.force and fa.body.torque == fb.body.torque


def _echo_bits(e) -> bytes:
    return _bits((e.range_m, e.point or (7.0, 7.0), e.weakness)) + bytes([e.point is None, e.sees_leader, e.from_leader])


@needs_core
@pytest.mark.parametrize("scenario", ["cruise", "room_patrol", "room_clutter"])
def test_compiled_sonar_is_the_python_reference_bit_for_bit(scenario, monkeypatch):
    """Random follower and leader poses (in rooms: walls, furniture, shadowing), randomised beams
    and mirror limits: the compiled cast equals cast_from, and face and corner returns alike."""
    monkeypatch.setenv(core.CORE_ENV, "compiled")  # the worlds get their compiled sonar whatever the suite runs on
    rng = np.random.default_rng(len(scenario))
    cfg = load_env_config(overrides={"randomization": {"enabled": True}})
    hits = 0
    for k in range(6):
        w = World(cfg, np.random.default_rng(k), scenario)
        s = w.sonar
        for _ in range(80):
            w.body.position = tuple(rng.uniform(-1.5, 1.5, 2).tolist())
            w.body.angle = float(rng.uniform(-math.pi, math.pi))
            w.space.reindex_shapes_for_body(w.body)
            fx, fy, _ = w.follower_pose()
            d, a = float(rng.uniform(0.15, 2.5)), float(rng.uniform(-0.6, 0.6)) + w.body.angle
            w.place_leader(fx + d * math.cos(a), fy + d * math.sin(a), float(rng.uniform(-math.pi, math.pi)))
            lf = w.leader_faces()
            for i in (0, 1):
                sx, sy, yaw = s.sensor_pose(w.body, i)
                ux, uy = math.cos(yaw), math.sin(yaw)
                got = s._compiled.cast(sx, sy, ux, uy, lf, w.static_faces, s._shadowed, w.space)
                ref = s.cast_from(w.space, sx, sy, ux, uy, lf, w.static_faces)
                assert _echo_bits(type(ref)(*got)) == _echo_bits(ref), (scenario, k, i, got, ref)
                hits += got[3]
                for face in lf + w.static_faces[:8]:
                    for mirror in (False, True):
                        a_, b_ = s._compiled.face_return(sx, sy, ux, uy, face, mirror), \
                            s.face_return(sx, sy, ux, uy, face, mirror)
                        assert (a_ is None) == (b_ is None) and (a_ is None or _bits(a_) == _bits(b_))
                    c_, d_ = s._compiled.corner_return(sx, sy, ux, uy, face[0], face[1]), \
                        s.corner_return(sx, sy, ux, uy, face[0], face[1])
                    assert (c_ is None) == (d_ is None) and (c_ is None or _bits(c_) == _bits(d_))
        for rho in rng.uniform(0.0, 5.0, 50).tolist() + list(s.beam.r):
            assert _bits((s._compiled.beam(rho),)) == _bits((s.beam(rho),))
    assert hits > 50  # the leader was echoed often enough for the test to mean something


@needs_core
def test_compiled_core_errors_name_what_is_wrong():
    p = robot.make_params(load_env_config().robot, World(load_env_config(), np.random.default_rng(0), "cruise").drive)
    fast = robot.make_compiled_core(p)
    with pytest.raises(RuntimeError, match="hold"):
        fast.step(0.0, 0.0, 0.0)
    with pytest.raises(RuntimeError, match="bind"):
        fast.step_body()
    with pytest.raises(ValueError, match="h must be positive"):
        fast.hold(0.5, 0.5, 0.0)
    solver = robot.SOLVER
    with pytest.raises(ValueError, match="mass_kg"):
        core.compiled.Core(dataclasses.replace(p, mass_kg=0.0), solver)
    with pytest.raises(ValueError, match="iterations"):
        core.compiled.Core(dataclasses.replace(p, iterations=0), solver)
    # the fields cross by name: a missing one is named, a wrong one too
    with pytest.raises(TypeError, match="params has no field slip_angle_rad"):
        core.compiled.Core(types.SimpleNamespace(**{k: v for k, v in vars(p).items() if k != "slip_angle_rad"}), solver)
    with pytest.raises(TypeError, match="params.drive.emf"):
        core.compiled.Core(dataclasses.replace(p, drive=dataclasses.replace(p.drive, emf=(1.0,))), solver)


def test_reference_errors_match_the_compiled_ones():
    p = World(load_env_config(), np.random.default_rng(0), "cruise").robot.params
    core = robot.PyCore(p)
    with pytest.raises(RuntimeError, match="hold"):
        core.step(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="h must be positive"):
        core.hold(0.5, 0.5, 0.0)


def test_missing_core_falls_back_to_the_reference_with_one_warning(monkeypatch):
    monkeypatch.setattr(core, "compiled", None)
    monkeypatch.setattr(core, "ERROR", "not built (test)")
    monkeypatch.setattr(core, "_warned", False)
    monkeypatch.delenv(core.CORE_ENV, raising=False)
    cfg = load_env_config()
    with pytest.warns(RuntimeWarning, match="Python reference") as rec:
        w = World(cfg, np.random.default_rng(0), "cruise")
        World(cfg, np.random.default_rng(1), "cruise")
    assert len(rec) == 1 and "not built (test)" in str(rec[0].message)
    assert isinstance(w.robot.core, robot.PyCore)
    w.step_period(0.5, 0.5)
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    with pytest.raises(ImportError, match="make core"):
        World(cfg, np.random.default_rng(0), "cruise")
    monkeypatch.setenv(core.CORE_ENV, "python")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert isinstance(World(cfg, np.random.default_rng(0), "cruise").robot.core, robot.PyCore)


def test_core_choice_refuses_an_unknown_value(monkeypatch):
    monkeypatch.setenv(core.CORE_ENV, "fortran")
    with pytest.raises(ValueError, match="SONARFOLLOW_CORE='fortran'.*auto, compiled, python"):
        core.choice()


@needs_core
def test_a_stale_build_is_refused(monkeypatch):
    """A build from another _core.c than the one in the tree is not used (it would drift)."""
    monkeypatch.setattr(core.compiled, "SOURCE_SHA256", "0" * 64)
    built, why = core._load_compiled()
    assert built is None and "stale" in why
    monkeypatch.undo()
    assert core._load_compiled() == (core.compiled, None)
