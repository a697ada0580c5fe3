"""The batched env's compiled step (``_core.step_envs``, ``envs/_batch.c``) against the single
env's Python step: every observation, reward, flag and info (its keys, their order, the types and
the exact bits) and the state left in the sub-envs' objects, over every scenario and world
variant, in both autoreset modes; its errors."""

import math
import os
import struct

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from sonarfollow.envs import core
from sonarfollow.envs.batch import SonarFollowVectorEnv
from sonarfollow.envs.config import SCENARIOS
from sonarfollow.envs.sonar_follow import SonarFollowEnv

pytestmark = pytest.mark.core  # the compiled core against its Python reference

needs_core = pytest.mark.skipif(core.compiled is None and os.environ.get(core.CORE_ENV) != "compiled",  # make test
                                reason=f"the compiled core sonarfollow.envs._core is {core.ERROR} "
                                       "(make core builds it)")


def _canon(v):
    """A value with its type and exact bits: floats by their IEEE bytes (0.0 != -0.0)."""
    if isinstance(v, dict):
        return ("dict", tuple((k, _canon(x)) for k, x in v.items()))
    if isinstance(v, (tuple, list)):
        return (type(v).__name__, tuple(_canon(x) for x in v))
    if isinstance(v, np.ndarray):
        return ("ndarray", v.dtype.str, v.shape, v.tobytes())
    if isinstance(v, float):
        return ("float", struct.pack("<d", v))
    return (type(v).__name__, v)


def _env_state(env) -> tuple:
    w, s = env.world, env.inputs
    return _canon((env.steps, env.prev_action, s.hist, s.since, s.last, s.prev, s.primed, w.t, w.leader_speed,
                   w._leader_vel_angle, w._leader_w, w.duty, w.contacts, w._touched, w.robot._held_key,
                   getattr(w.scenario, "target", None), getattr(w.scenario, "turning", None),
                   w.follower_pose(), w.leader_pose()))


VARIANTS = {"nominal": {}, "randomised": {"randomization": {"enabled": True}},
            "together": {"sonar": {"fire_together": True}, "randomization": {"enabled": True, "nominal_prob": 0.0}},
            "jitter": {"randomization": {"enabled": True, "nominal_prob": 0.0,
                                         "ranges": {"actuation_delay_s": [0.0, 0.03]}}}}


@pytest.mark.slow
@needs_core
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_compiled_batch_is_the_single_env_bit_for_bit(monkeypatch, mode, variant):
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    over = {**VARIANTS[variant], "episode": {"duration_s": 1.2}}  # short episodes: ends and resets inside
    n, seed, steps = len(SCENARIOS), 5, 60
    venv = SonarFollowVectorEnv(n, overrides=over, autoreset_mode=mode)
    assert venv._consts is not None
    singles = [SonarFollowEnv(overrides=over) for _ in range(n)]
    for env in singles:
        env._consts = None  # the reference: the Python step
    scen = [{"scenario": s} for s in SCENARIOS]  # one env per scenario
    obs, _ = venv.reset(seed=seed, options=None)
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    # the same scenario per env in both: reset both again with options, seeds continue per env
    for i, (env, sub) in enumerate(zip(singles, venv.envs)):
        o1, _ = env.reset(options=scen[i])
        o2, _ = sub.reset(options=scen[i])
        venv._obs[i] = o2
        assert o1.tobytes() == o2.tobytes()
    acts = np.random.default_rng(3).uniform(-0.4, 1.0, (steps, n, 2)).astype(np.float32)
    acts[10] = 0.0
    acts[11, :, 0] = -0.0
    pending = [False] * n
    ends = 0
    for k in range(steps):
        obs, rew, term, trunc, infos = venv.step_each(acts[k])
        for i, env in enumerate(singles):
            if pending[i]:
                o, info = env.reset(options=None)
                pending[i] = False
                assert obs[i].tobytes() == o.tobytes() and _canon(infos[i]) == _canon(info)
                continue
            o, r, t, u, info = env.step(acts[k, i])
            if t or u:
                ends += 1
                if mode is AutoresetMode.SAME_STEP:
                    final_obs, final_info = o, info
                    o, info = env.reset()
                    info = {**info, "final_obs": final_obs, "final_info": final_info}
                else:
                    pending[i] = True
            assert obs[i].tobytes() == o.tobytes(), (k, i)
            assert _canon((float(rew[i]), bool(term[i]), bool(trunc[i]))) == _canon((r, t, u))
            assert _canon(infos[i]) == _canon(info), (k, i)
            assert _env_state(venv.envs[i]) == _env_state(env), (k, i)
    assert ends >= n


@needs_core
def test_compiled_batch_falls_back_per_env_and_refuses_bad_input(monkeypatch):
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    """A sub-env whose world is on the Python reference steps itself inside the compiled call;
    wrong lengths, a bad observation buffer and a bad action row raise, naming the problem."""
    venv = SonarFollowVectorEnv(3)
    venv.reset(seed=1)
    ref = SonarFollowEnv()
    ref._consts = None
    ref.reset(seed=2)
    venv.envs[1].world._loop = None  # env 1 now steps in Python (its Python reference loop)
    a = np.full((3, 2), 0.5, np.float32)
    for _ in range(5):
        obs, rew, _, _, infos = venv.step_each(a)
        o, r, _, _, info = ref.step(a[1])
        assert obs[1].tobytes() == o.tobytes() and _canon(infos[1]) == _canon(info)
    step = core.compiled.step_envs
    envs, acts, mask, consts = venv.envs, [[0.1, 0.1]] * 3, [True] * 3, venv._consts
    with pytest.raises(ValueError, match="3 envs but 2 actions"):
        step(envs, acts[:2], mask, venv._obs, consts)
    with pytest.raises(ValueError, match="float32 array of"):
        step(envs, acts, mask, np.zeros((3, 12)), consts)
    with pytest.raises(ValueError, match="float32 array of"):
        step(envs, acts, mask, np.zeros((2, 12), np.float32), consts)
    with pytest.raises(TypeError, match="action 0 must be a list"):
        step(envs, [(0.1, 0.1)] * 3, mask, venv._obs, consts)
    with pytest.raises(ValueError, match="bad term"):
        step(envs, acts, mask, venv._obs, (*consts[:-1], ((1.0, ((7, 0, 1),)),)))
    fresh = SonarFollowVectorEnv(2)
    with pytest.raises(RuntimeError, match="call reset"):
        fresh.step_each(np.zeros((2, 2)))
    with pytest.raises(RuntimeError, match="call reset"):
        step(fresh.envs, [[0.0, 0.0]] * 2, [True] * 2, np.zeros((2, 12), np.float32), fresh._consts)
    assert math.isfinite(float(rew.sum()))


def _infos_canon(d):
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.append((k, "dict", _infos_canon(v)))
        elif v.dtype == object:
            out.append((k, "object", tuple(_canon(x) for x in v)))
        else:
            out.append((k, v.dtype.str, v.shape, v.tobytes()))
    return tuple(out)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_infos_are_gymnasiums_add_info(mode):
    """batch_infos gives Gymnasium's _add_info result (keys, order, dtypes, values, masks), the
    final_obs/final_info of SAME_STEP and the partial keys of NEXT_STEP resets included."""
    from sonarfollow.envs.batch import batch_infos

    n = 5
    venv = SonarFollowVectorEnv(n, overrides={"episode": {"duration_s": 0.5}}, autoreset_mode=mode)
    _, infos = venv.reset_each(seed=0)
    checked = 0
    for a in np.random.default_rng(1).uniform(-1, 1, (30, n, 2)):
        ref = {}
        for i, info in enumerate(infos):
            ref = venv._add_info(ref, info, i)
        assert _infos_canon(batch_infos(infos, n)) == _infos_canon(ref)
        checked += any("final_info" in x for x in infos)
        _, _, _, _, infos = venv.step_each(a)
    assert checked > 0 or mode is AutoresetMode.NEXT_STEP
    mixed = [{"a": {"x": 1.0}}, {"a": 2.0}]
    assert batch_infos(mixed, 2) is None
    ints = [{"k": 3}, {}, {"k": 4.5}]  # the first env's type decides the dtype, as in _add_info
    v3, ref = SonarFollowVectorEnv(3), {}
    for i, info in enumerate(ints):
        ref = v3._add_info(ref, info, i)
    got = batch_infos(ints, 3)
    assert got["k"].dtype == ref["k"].dtype and got["k"].tolist() == ref["k"].tolist()


@needs_core
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_single_env_compiled_step_is_its_reference(monkeypatch, scenario):
    monkeypatch.setenv(core.CORE_ENV, "compiled")
    """SonarFollowEnv.step (the compiled step_envs on one env) against _step_reference: whole
    infos, observations, rewards and the env's state bit for bit, episode end included."""
    fast, ref = SonarFollowEnv(scenario=scenario, overrides={"episode": {"duration_s": 2.0}}), \
        SonarFollowEnv(scenario=scenario, overrides={"episode": {"duration_s": 2.0}})
    ref._consts = None
    assert fast._consts is not None
    for env in (fast, ref):
        env.reset(seed=9)
    for a in np.random.default_rng(4).uniform(-0.5, 1.0, (50, 2)).astype(np.float32):
        got, want = fast.step(a), ref.step(a)
        assert _canon(got) == _canon(want)
        assert _env_state(fast) == _env_state(ref)
        if got[2] or got[3]:
            for env in (fast, ref):
                env.reset()
