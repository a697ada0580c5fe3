"""The compiled control period (``envs/_period.c``: ``_core.Leader``) against its Python
reference (``World.step_period``'s loop, ``World._drive_leader``, the scenarios' ``command``,
``SonarPair.cast``/``echo_width_us``, ``World.truth``'s methods): the same results bit for bit
in every scenario and world variant; the transcribed math functions against CPython's; the
errors."""

import math
import pickle

import numpy as np
import pytest

from sonarfollow.contract import InputState, ObservationSpec
from sonarfollow.envs import core
from sonarfollow.envs.config import SCENARIOS, load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.envs.sonar import SonarSignal
from sonarfollow.envs.world import World
from tests.envs.test_core import _bits, needs_core

pytestmark = pytest.mark.core  # the compiled core against its Python reference


def _period_bits(r) -> bytes:
    return _bits((r.ticks, r.collided, r.energy_j, r.leader_visible, r.echo_us, r.leader_echo))


def _state_bits(w: World) -> bytes:
    return _bits((w.follower_pose(), w.body_velocity(), w.leader_pose(), w.leader_velocity(), w.robot.state[:2],
                  w.t, w.leader_speed, w._leader_w, w._leader_vel_angle, w.duty, w.contacts,
                  tuple(w.body.force), w.body.torque))


VARIANTS = {
    "nominal": {},
    "randomised": {"randomization": {"enabled": True}},
    "together": {"sonar": {"fire_together": True}, "randomization": {"enabled": True}},
    "delayed": {"timing": {"actuation_delay_s": 0.02}},
    "jitter": {"randomization": {"enabled": True, "nominal_prob": 0.0,
                                 "ranges": {"actuation_delay_s": [0.0, 0.03]}}},
}


def _pair(monkeypatch, overrides: dict, scenario: str, seed: int) -> tuple[World, World]:
    cfg = load_env_config(None, overrides)
    worlds = []
    for which in ("compiled", "python"):
        monkeypatch.setenv(core.CORE_ENV, which)
        worlds.append(World(cfg, np.random.default_rng(seed), scenario))
    return worlds[0], worlds[1]


@pytest.mark.slow
@needs_core
@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_compiled_period_is_the_python_reference_bit_for_bit(monkeypatch, scenario, variant):
    """Every scenario (the transcribed commands and the called-back ones), in turn or together,
    with and without actuation delay or its jitter: the period's results, both bodies, the
    core's wheel state, the leader's drive state and the ground truth agree bit for bit."""
    fast, ref = _pair(monkeypatch, VARIANTS[variant], scenario, seed=SCENARIOS.index(scenario) * 10 + sorted(VARIANTS).index(variant))
    assert fast._loop is not None and ref._loop is None
    rng = np.random.default_rng(5)
    duties = rng.uniform(-1, 1, (90, 2))
    duties[rng.random(90) < 0.15] = 0.0  # repeated and zero pairs too
    compiled_periods = 0
    for dl, dr in duties.tolist():
        compiled_periods += not fast._space_busy()
        a, b = fast.step_period(dl, dr), ref.step_period(dl, dr)
        assert _period_bits(a) == _period_bits(b)
        assert _state_bits(fast) == _state_bits(ref)
        assert _bits(fast.truth()) == _bits(ref.truth())
    assert compiled_periods >= 89  # all but the first (pymunk's own check of the new bodies)
    assert fast.robot._held_key == ref.robot._held_key


@needs_core
def test_compiled_period_collides_as_the_reference(monkeypatch):
    """Contacts counted by pymunk's callbacks from inside the compiled cpSpaceStep: the same
    collisions, in a room with furniture and against the leader."""
    fast, ref = _pair(monkeypatch, {}, "room_clutter", seed=3)
    for w in (fast, ref):
        w.place_leader(0.45, 0.05, 0.3)
    hits = 0
    for _ in range(60):
        a, b = fast.step_period(1.0, 0.9), ref.step_period(1.0, 0.9)
        assert _period_bits(a) == _period_bits(b) and _state_bits(fast) == _state_bits(ref)
        hits += a.collided
    assert hits > 0


@needs_core
@pytest.mark.parametrize("scenario", [s for s in SCENARIOS if s not in ("absent_then_appearing", "room_patrol",
                                                                        "room_clutter")])
def test_transcribed_commands_are_the_scenarios(monkeypatch, scenario):
    """Leader.command equals Scenario.command on random times and on every boundary of the
    script (switch times, turn starts and ends, ramp ends) and the doubles next to them."""
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    cfg = load_env_config(None, {})
    for seed in range(6):
        w = World(cfg, np.random.default_rng(seed), scenario)
        sc = w.scenario
        kind, params = sc.compiled()
        assert kind == scenario
        edges = [0.0, 600.0, *params]
        for name in ("t0", "t_turn", "t_turn2", "t_leave", "ramp_s"):
            if hasattr(sc, name):
                edges += [getattr(sc, name) * k for k in (1, 2, 3)]
        if hasattr(sc, "turn_s"):
            edges += [sc.t_turn + sc.turn_s, sc.t_turn2 + sc.turn_s]
        if hasattr(sc, "t_leave"):
            edges.append(sc.t_leave + (math.pi / 2) / abs(sc.rate))
        times = [x for e in edges if math.isfinite(e) and e >= 0.0
                 for x in (e, math.nextafter(e, -1.0), math.nextafter(e, math.inf))]
        times += np.random.default_rng(seed).uniform(0.0, 60.0, 300).tolist()
        for t in times:
            assert _bits(w._loop.command(t, 0.25)) == _bits(sc.command(t, None)), (t, scenario)


@needs_core
def test_transcribed_math_is_cpythons():
    """hypot (vector_norm), remainder and atan2 as the compiled code runs them equal math's
    on random, tiny, huge, subnormal, signed-zero and non-finite arguments."""
    c = core.compiled
    rng = np.random.default_rng(11)
    xs = np.concatenate([rng.uniform(-5, 5, 20000), rng.uniform(-1e-3, 1e-3, 2000),
                         np.ldexp(rng.random(2000), rng.integers(-1074, 1000, 2000)) * rng.choice([-1, 1], 2000),
                         [0.0, -0.0, math.inf, -math.inf, math.nan, math.pi, -math.pi, 5e-324, 1e308]]).tolist()
    ys = xs[1:] + xs[:1]
    for x, y in zip(xs, ys):
        assert _bits((c.hypot(x, y),)) == _bits((math.hypot(x, y),)) or (math.isnan(c.hypot(x, y))
                                                                          and math.isnan(math.hypot(x, y)))
        assert _bits((c.atan2(y, x),)) == _bits((math.atan2(y, x),)) or (math.isnan(c.atan2(y, x))
                                                                          and math.isnan(math.atan2(y, x)))
        if math.isfinite(x):
            r = math.remainder(x, 2 * math.pi)
            assert _bits((c.remainder(x, 2 * math.pi),)) == _bits((r,))
    for k in range(-8, 9):  # exact half-way cases: the even multiple
        x = (k + 0.5) * 2.0
        assert _bits((c.remainder(x, 2.0),)) == _bits((math.remainder(x, 2.0),))


@needs_core
def test_pickled_compiled_world_continues_the_same(monkeypatch):
    """An env pickled mid-episode rebuilds its compiled period and goes on bit for bit."""
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    env = SonarFollowEnv(scenario="room_patrol")
    env.reset(seed=4)
    for _ in range(20):
        env.step(np.array([0.6, 0.5], np.float32))
    twin = pickle.loads(pickle.dumps(env))
    assert twin.world._loop is not None and twin.world._loop is not env.world._loop
    for a in np.random.default_rng(2).uniform(-1, 1, (40, 2)).astype(np.float32):
        o1, r1, t1, u1, i1 = env.step(a)
        o2, r2, t2, u2, i2 = twin.step(a)
        assert o1.tobytes() == o2.tobytes() and _bits((r1, t1, u1)) == _bits((r2, t2, u2))
        assert _bits((i1["follower_pose"], i1["leader_velocity"])) == _bits((i2["follower_pose"],
                                                                             i2["leader_velocity"]))


def test_observation_plan_is_the_reference():
    """InputState.observation (the per-feature plan) equals the feature-by-feature reference."""
    rng = np.random.default_rng(3)
    for over in ({}, {"observation": {"history": 3}}, {"observation": {"history": 2, "features": ["prev_duty",
                                                                                                  "ranges"]}}):
        spec = ObservationSpec.from_env(load_env_config(None, over))
        st = InputState(spec)
        for _ in range(50):
            st.push(tuple(int(x) if rng.random() < 0.8 else 0 for x in rng.integers(0, spec.max_ticks + 50, 2)))
            st.set_prev(*rng.choice([0.0, -0.0, 1.0, float(rng.uniform(-1, 1))], 2).tolist())
            assert st.observation().tobytes() == st.observation_reference().tobytes()


@needs_core
def test_compiled_period_errors_name_what_is_wrong(monkeypatch):
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    w = World(load_env_config(None, {}), np.random.default_rng(0), "cruise")
    Leader = core.compiled.Leader
    addresses = (1, 1, 1, 1, 1, 1, 1)
    with pytest.raises(ValueError, match="unknown kind"):
        Leader(w.leader, w.space, addresses, 0.01, 1.0, "zigzag", (), None, False)
    with pytest.raises(ValueError, match="s_curve takes 4 params, got 2"):
        Leader(w.leader, w.space, addresses, 0.01, 1.0, "s_curve", (0.1, 0.2), None, False)
    with pytest.raises(ValueError, match="address 3 is null"):
        Leader(w.leader, w.space, (1, 1, 1, 0, 1, 1, 1), 0.01, 1.0, "cruise", (0.3,), None, False)
    with pytest.raises(ValueError, match="h must be positive"):
        Leader(w.leader, w.space, addresses, -0.01, 1.0, "cruise", (0.3,), None, False)
    with pytest.raises(ValueError, match="room takes at least 7 params, got 3"):
        Leader(w.leader, w.space, addresses, 0.01, 1.0, "room", (0.1, 0.2, 0.3), w.scenario.command, True)
    with pytest.raises(TypeError, match="bound command"):
        Leader(w.leader, w.space, addresses, 0.01, 1.0, "absent_then_appearing", (0.1, 0.2, 1.0), lambda t, pose: (0.0, 0.0), True)
    with pytest.raises(TypeError, match="callable command"):
        Leader(w.leader, w.space, addresses, 0.01, 1.0, "callback", (), None, True)
    bare = Leader(w.leader, w.space, addresses, 0.01, 1.0, "cruise", (0.3,), None, False)
    with pytest.raises(RuntimeError, match="set_sonar"):
        bare.period(w.robot.core, 0.0, 0.0, 0.5, 0.5, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 0.0)
    with pytest.raises(TypeError, match="must be a sonarfollow.envs._core.Core"):
        w._loop.run(object(), 0, 2, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0)
    with pytest.raises(TypeError, match="takes 14 arguments"):
        w._loop.period(w.robot.core)
    signal = SonarSignal(*(0.0,) * 7)
    with pytest.raises(ValueError, match="substeps must be even"):
        w._loop.set_sonar(w.sonar._compiled, 1, (0.0,) * 6, (0.1, 0.1), [], 1, (0, 1, 1), signal, 100, False, 3)
    with pytest.raises(TypeError, match="a face must be a tuple"):
        w._loop.set_sonar(w.sonar._compiled, 1, (0.0,) * 6, (0.1, 0.1), [(1.0, 2.0)], 1, (0, 1, 1), signal, 100,
                          False, 4)
    # the signal crosses by name: a positional tuple is refused, naming the first field it lacks
    with pytest.raises(TypeError, match="signal has no field dropout_prob"):
        w._loop.set_sonar(w.sonar._compiled, 1, (0.0,) * 6, (0.1, 0.1), [], 1, (0, 1, 1), (0.0,) * 7, 100, False, 4)


@needs_core
def test_draws_in_c_are_the_generators_stream(monkeypatch):
    """The period's draws made in C on the env's bit generator (numpy's own distribution
    functions) are standard_normal(2), random(2) and uniform(lo, hi) of the Generator, in turn."""
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    w = World(load_env_config(None, {}), np.random.default_rng(0), "cruise")
    for seed in range(40):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        for k in range(60):
            lo, hi = (0.0, 0.03) if k % 3 else (0.01, 0.0)
            got = w._loop.draws(a.bit_generator.capsule, lo, hi, k % 2 == 0, 2)
            want = [*b.standard_normal(2).tolist(), *b.random(2).tolist()]
            want.append((int(round(b.uniform(lo, hi) / w.h)) if hi > 0 else 0) if k % 2 == 0 else 2)
            assert _bits(got) == _bits(want)
    with pytest.raises(ValueError):
        w._loop.draws(object(), 0.0, 0.0, False, 0)


@needs_core
@pytest.mark.parametrize("scenario", ["absent_then_appearing", "room_patrol", "room_clutter"])
def test_stateful_commands_keep_the_scenarios_state(monkeypatch, scenario):
    """The pose-steered scripts transcribed: their state (turning/done, target) stays in the
    Scenario object, read before each compiled run and written when it changes, so that a world
    stepped alternately by the compiled period and the Python reference goes on bit for bit."""
    fast, ref = _pair(monkeypatch, {}, scenario, seed=21)
    assert fast.scenario.compiled()[0] in ("absent_then_appearing", "room")
    changes = 0
    state = lambda sc: (getattr(sc, "turning", None), getattr(sc, "done", None), getattr(sc, "target", None))
    for k in range(500):
        before = state(fast.scenario)
        if k % 50 == 49:  # the reference's loop on the compiled world now and then
            loop, fast._loop = fast._loop, None
            a = fast.step_period(0.4, 0.4)
            fast._loop = loop
        else:
            a = fast.step_period(0.4, 0.4)
        b = ref.step_period(0.4, 0.4)
        assert _period_bits(a) == _period_bits(b) and _state_bits(fast) == _state_bits(ref)
        assert state(fast.scenario) == state(ref.scenario)
        changes += state(fast.scenario) != before
    assert changes >= 2  # the script turned (and stopped turning) in these 25 s


@needs_core
@pytest.mark.parametrize("scenario", ["cruise", "stop_and_go", "room_patrol"])
def test_changed_script_parameters_reach_the_compiled_loop(monkeypatch, scenario):
    """A scenario parameter set after the world compiled it (scenario.v = 0.0 stops the leader,
    as calibrate.py and tests do) is what the compiled loop runs from then on."""
    fast, ref = _pair(monkeypatch, {}, scenario, seed=2)
    for k in range(80):
        if k == 20:
            for w in (fast, ref):
                w.scenario.v = 0.0
        a, b = fast.step_period(0.2, 0.2), ref.step_period(0.2, 0.2)
        assert _period_bits(a) == _period_bits(b) and _state_bits(fast) == _state_bits(ref)
    assert fast.leader_speed == 0.0 or scenario == "room_patrol"  # room_patrol turns at 0.1 m/s
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    twin = pickle.loads(pickle.dumps(fast))
    twin.scenario.v = 0.3
    assert twin._loop is not None and twin._loop is not fast._loop and fast.scenario.v == 0.0
