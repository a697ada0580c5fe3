"""The Gymnasium layer: API conformance, determinism, errors, rendering."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

from sonarfollow.envs import ENV_ID
from sonarfollow.envs.config import ConfigError, load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv


def _rollout(env, seed, steps=120, action_seed=None):
    obs, info = env.reset(seed=seed)
    act_rng = np.random.default_rng(seed if action_seed is None else action_seed)
    out = [(obs.tobytes(), repr(info))]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(act_rng.uniform(-1, 1, 2))
        out.append((obs.tobytes(), r, term, trunc, repr(info)))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs.tobytes(), repr(info)))
    return out


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    check_env(SonarFollowEnv(), warn=True)


def _episode_length(env) -> int:
    env.reset(seed=0)
    n, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(2))
        n += 1
        done = term or trunc
    assert trunc and not term
    return n


@pytest.mark.parametrize("duration_s, steps", [(None, 500), (60.0, 1000), (3.0, 50)])
def test_one_place_truncates_at_the_configured_duration(duration_s, steps):
    """The env truncates at episode.duration_s; gymnasium.make adds no TimeLimit of its own
    that could disagree with an override."""
    kw = {} if duration_s is None else {"overrides": {"episode": {"duration_s": duration_s}}}
    env = gym.make(ENV_ID, **kw)
    assert env.spec.max_episode_steps is None
    assert _episode_length(env) == steps


def test_same_seed_same_rollout_bit_for_bit():
    cfg = load_env_config(overrides={"randomization": {"enabled": True}})
    a = _rollout(SonarFollowEnv(cfg), seed=7)
    b = _rollout(SonarFollowEnv(cfg), seed=7)
    assert a == b


def test_different_seeds_differ():
    """The same actions from two env seeds: only the env's own randomness can tell them apart."""
    a = _rollout(SonarFollowEnv(scenario="cruise"), seed=1, action_seed=0)
    b = _rollout(SonarFollowEnv(scenario="cruise"), seed=2, action_seed=0)
    assert a != b


def test_pickle_roundtrip_continues_identically():
    env = SonarFollowEnv(scenario="s_curve")
    env.reset(seed=3)
    for _ in range(10):
        env.step(np.array([0.4, 0.5]))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        o1, r1, *_ = env.step(np.array([0.6, 0.3]))
        o2, r2, *_ = clone.step(np.array([0.6, 0.3]))
        assert o1.tobytes() == o2.tobytes() and r1 == r2


def test_observation_is_only_what_the_uno_has():
    env = SonarFollowEnv(scenario="cruise")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,)  # 3 reading pairs, the previous action, the echo memory
    assert env.observation_space.contains(obs)
    prev = obs
    obs, *_ = env.step(np.array([0.3, -0.2]))
    spec = env.obs_spec
    duty = [spec.index("prev_duty_l"), spec.index("prev_duty_r")]
    np.testing.assert_array_equal(obs[duty], np.float32([0.3, -0.2]))
    lag = [spec.index(n) for n in ("range_l_1", "range_r_1", "range_l_2", "range_r_2")]
    now = [spec.index(n) for n in ("range_l_0", "range_r_0", "range_l_1", "range_r_1")]
    np.testing.assert_array_equal(obs[lag], prev[now])  # the history shifts by one reading pair


def test_nan_action_raises_and_out_of_range_is_clipped():
    env = SonarFollowEnv(scenario="cruise")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.inf]))
    with pytest.raises(ValueError, match="2 elements"):
        env.step(np.zeros(3))
    obs, *_ = env.step(np.array([5.0, -7.0]))
    assert obs[[env.obs_spec.index("prev_duty_l"), env.obs_spec.index("prev_duty_r")]].tolist() == [1.0, -1.0]


def test_rewards_are_named_and_sum_to_the_reward():
    env = SonarFollowEnv(scenario="cruise")
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([0.5, 0.5]))
    assert set(info["rewards"]) == {"gap", "in_band", "bearing", "collision", "lost", "effort", "search"}
    assert r == pytest.approx(sum(info["rewards"].values()))
    for key in ("gap_m", "bearing_rad", "collision", "leader_visible", "ticks", "energy_j"):
        assert key in info


def test_driving_into_the_leader_terminates_with_collision():
    env = SonarFollowEnv(scenario="stop_and_go", overrides={"leader": {"start_gap_m": 0.3}})
    env.reset(seed=0)
    env.unwrapped.world.scenario.v = 0.0
    for _ in range(100):
        _, r, term, _, info = env.step(np.array([1.0, 1.0]))
        if term:
            break
    assert term and info["collision"] and info["rewards"]["collision"] < 0


def test_render_rgb_array_shape():
    env = SonarFollowEnv(scenario="cruise", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8
    assert img.std() > 0  # something was drawn
    env.close()


def test_unknown_scenario_is_refused():
    with pytest.raises(ValueError, match="scenario"):
        SonarFollowEnv(scenario="moonwalk")


@pytest.mark.parametrize("overrides, key", [
    ({"robot": {"mass_kgg": 2.0}}, "robot.mass_kgg"),
    ({"robot": {"mass_kg": -1.0}}, "robot.mass_kg"),
    ({"sonar": {"baseline_m": 0.0}}, "sonar.baseline_m"),
    ({"sonar": {"n_rays": "many"}}, "sonar.n_rays"),
    ({"timing": {"physics_dt_s": 0.007}}, "timing"),
    ({"episode": {"scenarios": ["cruise", "tango"]}}, "episode.scenarios"),
    ({"robot": {"mu_lateral": 0.01}}, "robot"),
    ({"episode": {"scenario_weights": {"tango": 1.0}}}, "episode.scenario_weights"),
    ({"episode": {"scenario_weights": {"cruise": -1.0}}}, "scenario_weights.cruise"),
])
def test_bad_config_fails_at_load_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_env_config(overrides=overrides)


def test_bad_config_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("sonar:\n  noise_std: 0.01\n")
    with pytest.raises(ConfigError, match=r"sonar\.noise_std: unknown key"):
        SonarFollowEnv(str(p))
    p.write_text("sonar: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_env_config(p)
    with pytest.raises(ConfigError, match="not found"):
        load_env_config(tmp_path / "missing.yaml")


@pytest.mark.slow
def test_scenario_weights_shift_the_draw_and_default_to_uniform():
    def counts(overrides):
        env = SonarFollowEnv(overrides=overrides)
        names = [env.reset(seed=s)[1]["scenario"] for s in range(700)]
        return {n: names.count(n) for n in set(names)}

    uniform = counts(None)
    weighted = counts({"episode": {"scenario_weights": {"absent_then_appearing": 3.0, "cruise": 0.0}}})
    assert len(uniform) == 9 and min(uniform.values()) > 50
    assert "cruise" not in weighted and weighted["absent_then_appearing"] > 2 * max(
        v for k, v in weighted.items() if k != "absent_then_appearing")
