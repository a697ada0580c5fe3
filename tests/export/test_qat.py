"""Quantisation-aware fine-tuning: the fake-quant forward is the integer arithmetic, bit for bit;
its gradients train; the DAgger loop is deterministic and never returns worse than its start;
the export and the int8 agent take the option with clear errors."""

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import sonarfollow

from sonarfollow.contract import NO_ECHO, PWM_MAX, ObservationSpec
from sonarfollow.envs.config import dump_env_config, load_env_config
from sonarfollow.export.actor import ModelError
from sonarfollow.export.qat import (SEARCH_TAIL_PERIODS, FakeQuantActor, QATConfig, QATResult, closed_loop_quality,
                                    fit, qat_finetune, quantize_with_qat, resolve_qat, search_rollout,
                                    search_schedules, training_env_config)
from sonarfollow.export.quantize import calibrate, forward_int, quantize

from .conftest import N_OBS, random_actor

pytestmark = pytest.mark.torch_numerics  # run again by `make test` under another numeric configuration

TINY = QATConfig(rounds=1, epochs=2, batch_size=512, select_episodes=1)


@pytest.fixture(scope="module")
def spec(env_cfg):
    return ObservationSpec.from_env(env_cfg)


@pytest.fixture(scope="module")
def small_actor():
    return random_actor((N_OBS, 16, 16, 2), seed=3)


def _tuned(small_actor, spec):
    """A fine-tuned fake-quant actor: fitted (through the STE) to targets the PTQ model misses."""
    obs = spec.random_observations(3000, 1)
    fq = FakeQuantActor(small_actor, spec, calibrate(small_actor, obs))
    target = np.clip(small_actor.act(obs) + 0.1, -1, 1)
    torch.manual_seed(0)
    fit(fq, obs, target, epochs=3, batch_size=256, learning_rate=1e-3, seed=0)
    return fq, obs


def test_fake_quant_forward_is_the_integer_reference_bit_for_bit(small_actor, spec):
    fq, obs = _tuned(small_actor, spec)
    tuned = fq.to_actor()
    moved = max(float(np.abs(a - b).max()) for a, b in zip(tuned.weights, small_actor.weights))
    assert moved > 1e-3, "the fit did not move the weights: the test would prove nothing"
    q = quantize(tuned, spec, obs, act_max=fq.act_max)
    x = spec.ints_from_obs(spec.random_observations(10_000, 7))
    got = fq(x).detach().numpy()
    assert np.array_equal(got, np.rint(got)), "the fake-quant forward left the integers"
    want = forward_int(q, x)
    assert np.array_equal(got.astype(np.int64), want), f"{np.sum(got != want)} of {want.size} outputs differ"
    # and the layers it computed are the export's integers (weights, biases, shifts)
    assert np.array_equal(fq.quantize(obs).layers[0].w, q.layers[0].w)


def test_straight_through_gradients_reach_every_parameter(small_actor, spec):
    obs = spec.random_observations(500, 2)
    fq = FakeQuantActor(small_actor, spec, calibrate(small_actor, obs))
    loss = torch.mean(fq(spec.ints_from_obs(obs)) ** 2)
    loss.backward()
    for i, p in enumerate(fq.parameters()):
        assert p.grad is not None and float(p.grad.abs().max()) > 0, f"parameter {i} gets no gradient"


def test_fit_learns_through_the_integer_arithmetic_and_never_worsens_it(small_actor, spec):
    """A duty offset of 0.1 is a bias the STE fit must learn: the exact integer loss falls a lot."""
    obs = spec.random_observations(3000, 1)
    fq = FakeQuantActor(small_actor, spec, calibrate(small_actor, obs))
    target = np.clip(small_actor.act(obs) + 0.1, -1, 1)
    before, after = fit(fq, obs, target, epochs=5, batch_size=256, learning_rate=1e-3, seed=0)
    exact = float(np.mean((forward_int(fq.quantize(obs), spec.ints_from_obs(obs)) / PWM_MAX - target) ** 2))
    assert exact == pytest.approx(after, rel=1e-12), "the kept weights are not the best epoch's"
    assert after < 0.5 * before
    # a learning rate far too large: the kept weights are still never worse than the start
    fq2 = FakeQuantActor(small_actor, spec, calibrate(small_actor, obs))
    b2, a2 = fit(fq2, obs, small_actor.act(obs), epochs=2, batch_size=256, learning_rate=0.5, seed=0)
    assert a2 <= b2


@pytest.mark.slow
def test_qat_finetune_is_deterministic_and_returns_its_best_round(small_actor, spec, env_cfg):
    a = qat_finetune(small_actor, spec, env_cfg, TINY)
    b = qat_finetune(small_actor, spec, env_cfg, TINY)
    for wa, wb in zip(a.actor.weights + a.actor.biases, b.actor.weights + b.actor.biases):
        assert np.array_equal(wa, wb)
    assert [h["on_policy_mse"] for h in a.history] == [h["on_policy_mse"] for h in b.history]
    assert len(a.history) == TINY.rounds + 1
    assert a.best_round == int(np.argmin([h["on_policy_mse"] for h in a.history]))
    q = quantize(a.actor, spec, spec.random_observations(10, 0), act_max=a.act_max)
    x = spec.ints_from_obs(spec.random_observations(2000, 5))
    assert np.array_equal(forward_int(q, x), forward_int(a.q, x))
    assert np.array_equal(forward_int(a.q, a.q.golden_in), a.q.golden_out)


@pytest.mark.slow
def test_qat_with_clip_point_search_returns_the_model_of_its_clip_points(small_actor, spec, env_cfg):
    from dataclasses import replace

    res = qat_finetune(small_actor, spec, env_cfg, replace(TINY, search_clip_points=True))
    q = quantize(res.actor, spec, spec.random_observations(10, 0), act_max=res.act_max)
    x = spec.ints_from_obs(spec.random_observations(2000, 5))
    assert np.array_equal(forward_int(q, x), forward_int(res.q, x))


def test_search_schedules_lose_the_leader_every_way(spec):
    calib = spec.random_observations(2000, 4)
    sch = search_schedules(spec, calib, levels=3)
    assert len({len(sc) for sc in sch}) == 1
    lasts = {sc[0] for sc in sch}
    assert (NO_ECHO, NO_ECHO) in lasts  # never echoed
    echoes = sorted({t for t, _ in lasts if t != NO_ECHO})
    assert len(echoes) == 3 and all(0 < t < spec.max_ticks for t in echoes)
    # both sides echoed last: also each side alone a little longer
    assert len(sch) == 3 * 3 * 3 + 3 + 3 + 1
    assert any(sc[10] == (sc[0][0], NO_ECHO) and sc[0][1] != NO_ECHO for sc in sch)
    for sc in sch:  # silence until the memory saturates, and past it
        assert all(p == (NO_ECHO, NO_ECHO) for p in sc[-(spec.memory_periods + SEARCH_TAIL_PERIODS):])


def test_search_rollout_feeds_back_the_duty_through_the_firmware_state(spec):
    pl, pr = spec.index("prev_duty_l"), spec.index("prev_duty_r")
    sl, ll = spec.index("since_echo_l"), spec.index("last_range_l")
    policy = lambda o: np.stack([0.5 * o[:, pl] + 0.2, 0.5 * o[:, pr] - 0.1], axis=1)  # noqa: E731
    sch = [[(1000, 1200)] * 3 + [(NO_ECHO, NO_ECHO)] * (spec.memory_periods + 5)]
    obs, act = search_rollout(policy, spec, sch)
    assert obs.shape == (len(sch[0]), 1, spec.n) and act.shape == (len(sch[0]), 1, 2)
    assert np.array_equal(obs[1:, 0, pl], act[:-1, 0, 0].astype(np.float32))  # the previous duty, fed back
    since = np.rint(obs[:, 0, sl] * spec.memory_periods)
    assert list(since[:3]) == [0, 0, 0] and list(since[3:8]) == [1, 2, 3, 4, 5] and since[-1] == spec.memory_periods
    assert np.allclose(obs[:, 0, ll], 1000 / spec.max_ticks)  # the last echo, held
    assert np.allclose(act[-1, 0], [0.4, -0.2], atol=1e-6)  # the recurrence's fixed point


def test_qat_with_search_states_scores_its_no_echo_fixed_points(small_actor, spec, env_cfg):
    from dataclasses import replace

    cfg = replace(TINY, search_states=True, search_weight=2)
    calib = spec.random_observations(500, 8)
    res = qat_finetune(small_actor, spec, env_cfg, cfg, calib_obs=calib, act_max=calibrate(small_actor, calib))
    n_sched = len(search_schedules(spec, calib))
    assert res.history[0]["rows"] == len(calib) + 2 * n_sched * SEARCH_TAIL_PERIODS
    for h in res.history:
        assert h["score"] == pytest.approx(h["on_policy_mse"] + h["search_mse"])
    assert res.best_round == int(np.argmin([h["score"] for h in res.history]))


def test_quantize_with_qat_keeps_the_variant_that_drives_best(small_actor, spec, env_cfg, monkeypatch):
    import sonarfollow.export.qat as qat_mod
    import sonarfollow.export.quantize as quant_mod
    import sonarfollow.export.quantize as search_mod

    calib = spec.random_observations(200, 2)
    monkeypatch.setattr(quant_mod, "calibration_observations", lambda actor, env: calib)
    monkeypatch.setattr(search_mod, "search_clip_points", lambda actor, spec, obs, **kw: calibrate(actor, obs))
    monkeypatch.setattr(qat_mod, "int8_policy", lambda q: q)  # the "policy" scored is the model itself
    seen = []

    def finetune(actor, spec_, env, cfg, calib_obs=None, act_max=None, log=None):
        seen.append((cfg.search_states, calib_obs is calib, act_max is not None))
        q = quantize(actor, spec_, calib if calib_obs is None else calib_obs, act_max=act_max)
        q.search_states = cfg.search_states  # tells the variants apart
        return QATResult(actor, act_max, q)

    monkeypatch.setattr(qat_mod, "qat_finetune", finetune)
    m = qat_mod.SELECT_MARGIN
    for qualities, want in (({False: 1.2, True: 1.5}, "distil+search"), ({False: 1.5, True: 1.2}, "distil"),
                            ({False: 1.4, True: 1.4 + 0.9 * m}, "distil")):  # within the margin: plain distillation
        seen.clear()
        monkeypatch.setattr(qat_mod, "closed_loop_quality",
                            lambda q, env, base, n, qs=qualities: {"quality": qs[q.search_states], "n": n})
        q, res = quantize_with_qat(small_actor, spec, env_cfg, QATConfig(select_episodes=3))
        assert res.variant == want and q.search_states == (want == "distil+search")
        assert {k: v["quality"] for k, v in res.selection.items()} == {"distil": qualities[False],
                                                                         "distil+search": qualities[True]}
        assert seen == [(False, True, True), (True, True, True)]  # one calibration and clip search for both
        assert res.q is q and q.source_digest == small_actor.digest()
    seen.clear()
    q, res = quantize_with_qat(small_actor, spec, env_cfg, QATConfig(select_episodes=0))
    assert res.variant == "distil" and res.selection == {} and seen == [(False, False, False)]


def test_a_training_world_of_another_observation_is_refused_before_any_rollout(small_actor, spec, monkeypatch):
    import sonarfollow.export.quantize as quant_mod

    def no_rollouts(*a, **k):
        raise AssertionError("rolled out before checking the observation")

    monkeypatch.setattr(quant_mod, "calibration_observations", no_rollouts)
    other = load_env_config(overrides={"observation": {"history": 2}})
    with pytest.raises(ModelError, match="observation differs"):
        quantize_with_qat(small_actor, spec, other, TINY)


def test_closed_loop_quality_counts_as_the_evaluation_does(env_cfg):
    from sonarfollow.evaluation.evaluate import run_episode
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    short = load_env_config(overrides={"episode": {"duration_s": 4.0, "scenarios": ["cruise", "absent_then_appearing"]}})
    policy = lambda obs: np.array([0.45, 0.4], np.float32)  # noqa: E731
    got = closed_loop_quality(policy, short, seed_base=5000, episodes_per_scenario=2)

    class Agent:
        def reset(self):
            pass

        def act(self, obs):
            return policy(obs)

    env = SonarFollowEnv(short)
    eps = [run_episode(Agent(), env, sc, 5000 + 100 * i + k) for i, sc in enumerate(short.episode.scenarios)
           for k in range(2)]
    steps = sum(e.steps for e in eps)
    assert got["in_band"] == pytest.approx(sum(e.in_band for e in eps) / steps)
    assert got["echoed"] == pytest.approx(sum(e.echoed for e in eps) / steps)
    assert got["collisions"] == pytest.approx(np.mean([e.collision for e in eps]))
    assert 0 < got["echoed"] < 1 and got["quality"] == pytest.approx(got["in_band"] + got["echoed"] - got["collisions"])


def test_training_env_config_is_read_from_the_run_folder(tmp_path, env_cfg):
    model = tmp_path / "best_model.zip"
    with pytest.warns(RuntimeWarning, match="no config.yaml beside it"):
        assert training_env_config(model, env_cfg) is env_cfg  # no config.yaml: the fallback, said
    randomized = load_env_config(Path(sonarfollow.__file__).parent / "configs" / "env" / "randomized.yaml")
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"train": {}, "env": dump_env_config(randomized)}))
    got = training_env_config(model, env_cfg)
    assert got.randomization.enabled and not env_cfg.randomization.enabled
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"train": {}}))
    with pytest.raises(ModelError, match="'env' mapping"):
        training_env_config(model, env_cfg)


@pytest.mark.parametrize("kw, match", [({"rounds": -1}, "rounds"), ({"epochs": 0}, "epochs"),
                                        ({"learning_rate": 0.0}, "learning_rate"), ({"batch_size": 2.5}, "batch_size"),
                                        ({"seed": True}, "seed"), ({"search_clip_points": 1}, "search_clip_points"),
                                        ({"search_states": "yes"}, "search_states"), ({"search_weight": 0}, "search_weight"),
                                        ({"select_episodes": 100}, "select_episodes"),
                                        ({"select_episodes": -1}, "select_episodes")])
def test_bad_qat_config_is_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        QATConfig(**kw)


def test_qat_option_values():
    assert resolve_qat("on") is True and resolve_qat("off") is False and resolve_qat(False) is False
    with pytest.raises(ValueError, match="qat option 'maybe'"):
        resolve_qat("maybe")
    with pytest.raises(ValueError, match="qat option 2"):
        resolve_qat(2)


def test_fake_quant_refuses_wrong_clip_points(small_actor, spec):
    with pytest.raises(ValueError, match="act_max"):
        FakeQuantActor(small_actor, spec, [np.ones(16)])
    with pytest.raises(ModelError, match="inputs"):
        FakeQuantActor(random_actor((N_OBS + 1, 16, 2)), spec, [np.ones(16)])


def test_unknown_int8_agent_kind_is_refused(env_cfg):
    from sonarfollow.agents.registry import make_agent

    with pytest.raises(ValueError, match="int8-qat"):
        make_agent("int8-fast:model.zip", env_cfg)


@pytest.fixture(scope="module")
def short_env_yaml(tmp_path_factory):
    path = tmp_path_factory.mktemp("env") / "short.yaml"
    path.write_text(yaml.safe_dump({"episode": {"duration_s": 3.0}}))
    return path


@pytest.mark.slow
def test_export_and_int8_agent_share_the_qat_model(sb3_model_path, short_env_yaml, monkeypatch):
    import sonarfollow.export.qat as qat_mod
    from sonarfollow.agents.registry import make_agent
    from sonarfollow.export.export import build_c_export

    monkeypatch.setattr(qat_mod, "QATConfig", lambda: TINY)  # the export's default config, tiny here
    q, _, meta = build_c_export(sb3_model_path, str(short_env_yaml), qat=True)
    assert meta["qat"] is not None and len(meta["qat"]["rounds"]) == TINY.rounds + 1
    agent = make_agent(f"int8-qat:{sb3_model_path}", load_env_config(short_env_yaml))
    x = q.inputs.ints_from_obs(q.inputs.random_observations(2000, 3))
    assert np.array_equal(forward_int(agent.q, x), forward_int(q, x))
    q_ptq, _, meta_ptq = build_c_export(sb3_model_path, str(short_env_yaml), qat="off")
    assert meta_ptq["qat"] is None
    with pytest.raises(ValueError, match="qat option"):
        build_c_export(sb3_model_path, str(short_env_yaml), qat="sometimes")
