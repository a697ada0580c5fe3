"""The evaluation suite: held-out seeds, metric arithmetic, determinism, outputs."""

import math

import numpy as np
import pytest

from sonarfollow.evaluation.evaluate import (EVAL_SEED_BASE, Episode, evaluate, markdown_table, run_suite, suite,
                                         summarise)
from sonarfollow.envs.config import load_env_config
from sonarfollow.common.jsonio import read_json
from tests.test_jsonio import strict_loads


def test_suite_seeds_are_held_out_and_cover_every_scenario():
    cfg = load_env_config()
    jobs = suite(cfg, 3)
    assert len(jobs) == 3 * len(cfg.episode.scenarios)
    assert {sc for sc, _ in jobs} == set(cfg.episode.scenarios)
    assert min(s for _, s in jobs) >= EVAL_SEED_BASE
    assert len({s for _, s in jobs}) == len(jobs)


def test_summary_pools_episodes():
    a = Episode("x", 1, steps=10, in_range=4, sq_err=0.04, in_band=5, collision=True, dduty=1.0, energy_j=2.0)
    b = Episode("x", 2, steps=10, in_range=0, sq_err=0.0, in_band=0, lost=True, dduty=0.0, energy_j=4.0)
    s = summarise([a, b])
    assert s["in_beam_rms_m"] == pytest.approx(0.1)  # sqrt(0.04 / 4), only in-range steps count
    assert s["in_band"] == pytest.approx(0.25)
    assert s["collision_rate"] == 0.5 and s["lost_rate"] == 0.5
    assert s["dduty"] == pytest.approx(0.05) and s["energy_j"] == pytest.approx(3.0)


@pytest.mark.slow
def test_suite_is_deterministic_serial_and_parallel():
    cfg = load_env_config(overrides={"episode": {"duration_s": 3.0}})
    a = run_suite("s-path", cfg, seeds=2, workers=1, progress=False)
    b = run_suite("s-path", cfg, seeds=2, workers=2, progress=False)
    assert [e.__dict__ for e in a] == [e.__dict__ for e in b]


@pytest.mark.slow
def test_evaluate_writes_json_markdown_and_plots(tmp_path):
    env_yaml = tmp_path / "short.yaml"
    env_yaml.write_text("episode:\n  duration_s: 2.0\n")
    by = evaluate("s-path", str(env_yaml), seeds=1, workers=1, out_dir=tmp_path / "out")
    data = read_json(tmp_path / "out" / "metrics.json")
    n = len(load_env_config().episode.scenarios)  # one seed of every scenario (9 with the two rooms)
    assert data["metrics"]["overall"]["episodes"] == n == by["overall"]["episodes"]
    assert "| **overall** (mean over scenarios) |" in (tmp_path / "out" / "metrics.md").read_text()
    for png in ("gap.png", "trajectories.png"):
        assert (tmp_path / "out" / png).stat().st_size > 1000


@pytest.mark.slow
def test_metrics_json_is_strict_and_reads_back_never_reacquired_as_infinite(tmp_path):
    """The S-path follower loses the receding leader of leaving_cones for good (a reacquire time
    of ∞) and never has the absent leader in its beam in 7 s (an undefined RMS): both are null
    in metrics.json, which a strict parser takes, and read back the table printed from memory."""
    env_yaml = tmp_path / "short.yaml"
    env_yaml.write_text("episode:\n  duration_s: 7.0\n  scenarios: [leaving_cones, absent_then_appearing]\n"
                        # corners seen within the faces' beam to 1 m (what these two episodes were chosen
                        # for: with the wider small-target beam the S-path keeps both leaders in view)
                        "sonar:\n  corner_echo_range_m: 1.0\n  small_target_half_width_deg: [[0.15, 20.0], [0.45, 9.5], "
                        "[1.45, 9.5], [2.6, 2.6]]\n")
    by = evaluate("s-path", str(env_yaml), seeds=1, workers=1, out_dir=tmp_path / "out")
    assert by["overall"]["reacquire_p90_s"] == math.inf and math.isnan(by["absent_then_appearing"]["in_beam_rms_m"])
    text = (tmp_path / "out" / "metrics.json").read_text()
    raw = strict_loads(text)  # raises on Infinity / NaN
    assert raw["metrics"]["overall"]["reacquire_p90_s"] is None
    assert raw["metrics"]["absent_then_appearing"]["in_beam_rms_m"] is None
    assert None in next(e for e in raw["episodes"] if e["scenario"] == "leaving_cones")["reacquire_s"]
    back = read_json(tmp_path / "out" / "metrics.json")
    assert back["metrics"]["overall"]["reacquire_p90_s"] == math.inf
    assert math.isnan(back["metrics"]["absent_then_appearing"]["in_beam_rms_m"])
    assert math.inf in next(e for e in back["episodes"] if e["scenario"] == "leaving_cones")["reacquire_s"]
    assert markdown_table(back["metrics"]) == markdown_table(by) and "∞" in markdown_table(back["metrics"])


class _Parked:
    name = "parked"

    def reset(self):
        pass

    def act(self, obs):
        return np.zeros(2)


def test_a_leader_never_seen_counts_as_lost():
    """Not acquiring the leader is no better than losing it: the metric must not reward it."""
    from sonarfollow.evaluation.evaluate import run_episode
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    far = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 3.0}, "leader": {"start_gap_m": 6.0}}))
    ep = run_episode(_Parked(), far, "cruise", EVAL_SEED_BASE)  # 6 m ahead, beyond the 4 m range
    assert ep.in_range == 0 and ep.lost
    assert summarise([ep])["lost_rate"] == 1.0
    # the same parked follower with the leader in range from the start has not lost it
    near = SonarFollowEnv(load_env_config(overrides={"episode": {"duration_s": 1.0}}))
    ep = run_episode(_Parked(), near, "cruise", EVAL_SEED_BASE)
    assert ep.in_range == ep.steps and not ep.lost
