"""Whether a scenario is followable is a property of the robot: each scenario states its
leader's peak speed, each episode records the leader's actual peak and its robot's top speed,
and the tables put the episodes a robot could not physically follow apart."""

import numpy as np
import pytest

from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.robustness import robust_config
from sonarfollow.envs.scenarios import REGISTRY
from sonarfollow.envs.world import World
from sonarfollow.evaluation.evaluate import Episode, markdown_table, run_episode, summarise_by_scenario
from sonarfollow.agents.registry import make_agent
from sonarfollow.envs.sonar_follow import SonarFollowEnv


def test_every_scenario_states_its_leaders_peak_speed():
    vmax = load_env_config().leader.max_speed_m_s
    peaks = {name: cls.peak_speed_m_s(vmax) for name, cls in REGISTRY.items()}
    assert all(0.0 < v <= vmax for v in peaks.values()), peaks
    assert peaks["speed_ramp"] == peaks["leaving_cones"] == vmax and peaks["room_clutter"] == 0.3


def test_the_nominal_robot_outruns_every_nominal_leader_and_randomised_ones_vary():
    nominal = World(load_env_config(), np.random.default_rng(0), "cruise").top_speed_m_s()
    assert nominal == pytest.approx(0.7185, abs=5e-4) and nominal > load_env_config().leader.max_speed_m_s
    cfg = robust_config(load_env_config())
    tops = [World(cfg, np.random.default_rng(s), "cruise").top_speed_m_s() for s in range(40)]
    assert min(tops) < 0.7 < max(tops)  # some randomised robots are slower than the leader can be


def test_an_episode_records_the_leaders_peak_and_its_robots_top_speed():
    env = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 6.0}}))
    ep = run_episode(make_agent("s-path", env.cfg), env, "cruise", 3)
    assert ep.robot_top_m_s == pytest.approx(env.world.top_speed_m_s())
    assert 0.1 < ep.leader_peak_m_s <= REGISTRY["cruise"].peak_speed_m_s(env.cfg.leader.max_speed_m_s) + 1e-9
    assert ep.feasible


def test_infeasible_episodes_are_reported_apart():
    eps = [Episode("cruise", k, steps=10, in_band=10, leader_peak_m_s=0.5, robot_top_m_s=0.7) for k in range(3)]
    eps.append(Episode("cruise", 9, steps=10, left_behind=True, leader_peak_m_s=0.72, robot_top_m_s=0.65))
    by = summarise_by_scenario(eps, bootstrap=0)
    assert by["feasible"]["episodes"] == 3 and by["infeasible"]["episodes"] == 1
    assert by["feasible"]["left_behind_rate"] == 0.0 and by["infeasible"]["left_behind_rate"] == 1.0
    assert "leader outran the robot" in markdown_table(by)
    assert "feasible" not in summarise_by_scenario(eps[:3], bootstrap=0)  # all followable: no split
