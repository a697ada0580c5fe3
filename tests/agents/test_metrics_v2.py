"""Evaluation v2's metrics on hand-made episodes whose answers are known: a follower that holds
d_safe exactly, one that stops dead while the leader drives on, one that loses the leader at a
known step; the overall row as the mean over scenarios; the paired comparisons and the fidelity
verdict; the flagged scenario is the one no agent can do."""

import math

import numpy as np
import pytest

from sonarfollow.evaluation.evaluate import (LEFT_BEHIND_M, LOST_AFTER_S, VALIDATION_SEED_BASE, Episode, Recorder,
                                         markdown_table, run_suite, summarise, summarise_by_scenario)
from sonarfollow.evaluation.paired import FIDELITY_EPISODES, PairingError, fidelity, mcnemar, paired, paired_table
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.scenarios import REGISTRY, TRACKABLE

CFG = load_env_config()
D = CFG.reward.safety_distance_m
DT = CFG.timing.control_period_s
RUN = int(round(LOST_AFTER_S / DT))  # steps in 2 s


def _info(t: float, gap: float, visible: bool = True, in_beam: bool = True, collision: bool = False) -> dict:
    return {"t_s": t, "gap_m": gap, "leader_visible": visible, "leader_in_beam": in_beam, "collision": collision,
            "energy_j": 0.0, "follower_pose": (0.0, 0.0, 0.0), "leader_pose": (gap, 0.0, 0.0)}


def _episode(gaps, visible=None, scenario="cruise", seed=0) -> Episode:
    rec = Recorder(scenario, seed, CFG)
    for k, g in enumerate(gaps):
        rec.step(_info(k * DT, g, True if visible is None else visible[k]), (0.0, 0.0))
    return rec.finish()


def test_a_follower_holding_d_safe_exactly_has_no_error_and_no_failure():
    ep = _episode([D] * 500)
    assert ep.track_err_m == 0.0 and not ep.left_behind and not ep.lost and ep.final_gap_m == D
    s = summarise([ep], bootstrap=0)
    assert s["track_err_median_m"] == s["track_err_mean_m"] == s["in_beam_rms_m"] == 0.0
    assert s["in_band"] == 1.0 and s["left_behind_rate"] == 0.0 and s["lost_rate"] == 0.0


def test_a_follower_that_stops_dead_is_left_behind_two_seconds_after_its_gap_passes_the_margin():
    v, n = 0.3, 500  # the leader drives on at 0.3 m/s; the follower stands
    gaps = [D + v * k * DT for k in range(n)]
    ep = _episode(gaps)
    assert ep.track_err_m == pytest.approx(math.sqrt(np.mean([(g - D) ** 2 for g in gaps])))
    assert ep.left_behind
    first_over = next(k for k, g in enumerate(gaps) if g > D + LEFT_BEHIND_M)
    # cut just before the 2 s run completes: not yet left behind
    assert not _episode(gaps[:first_over + RUN - 1]).left_behind
    assert _episode(gaps[:first_over + RUN]).left_behind
    # the in-beam RMS would not see it if the leader left the beam: the tracking error does
    blind = Recorder("cruise", 0, CFG)
    for k, g in enumerate(gaps):
        blind.step(_info(k * DT, g, visible=g < D + 0.5, in_beam=g < D + 0.5), (0.0, 0.0))
    blind = blind.finish()
    s = summarise([blind], bootstrap=0)
    assert s["in_beam_rms_m"] < 0.5 < s["track_err_median_m"]


def test_a_leader_that_starts_far_away_is_approached_not_left():
    """absent_then_appearing: the gap starts beyond the margin and closes; that is no failure."""
    start = D + LEFT_BEHIND_M + 1.0
    closing = [max(D, start - 0.01 * k) for k in range(400)]  # 0.17 m/s closing: > 2 s beyond the margin
    assert not _episode(closing).left_behind
    assert _episode([start] * 400).left_behind  # never came near, and far at the end
    assert _episode(closing + [D + v * k * DT for v in (0.3,) for k in range(200)]).left_behind  # then dropped


def test_a_follower_that_loses_the_leader_at_a_known_step():
    k_lost, n = 120, 400
    ep = _episode([D] * n, visible=[k < k_lost for k in range(n)])
    assert ep.lost and ep.reacquire_s == [math.inf] and ep.echoed == k_lost
    assert not ep.left_behind and ep.track_err_m == 0.0  # echo lost, yet still behind the leader
    assert not _episode([D] * (k_lost + RUN - 1), visible=[k < k_lost for k in range(k_lost + RUN - 1)]).lost
    back = _episode([D] * n, visible=[not (k_lost <= k < k_lost + 10) for k in range(n)])
    assert not back.lost and back.reacquire_s == [pytest.approx(10 * DT)]


def test_overall_is_the_mean_over_scenarios_and_pooled_is_kept():
    eps = [_episode([D + 0.1] * 100, scenario="cruise", seed=s) for s in range(9)]
    eps.append(_episode([D + 1.0] * 100, scenario="s_curve"))
    spread = [_episode([D + e] * 100, scenario="stop_and_go", seed=s) for s, e in enumerate((0.1, 0.2, 0.3, 0.4))]
    by = summarise_by_scenario(spread + [_episode([D] * 100, scenario="cruise")], bootstrap=500)
    lo, hi = by["overall"]["track_err_median_m_ci"]  # (stop_and_go's median + 0) / 2, resampled within it
    assert by["overall"]["track_err_median_m"] == pytest.approx(0.125)
    assert 0.05 - 1e-12 <= lo < 0.125 < hi <= 0.2 + 1e-12
    by = summarise_by_scenario(eps, bootstrap=200)
    assert by["cruise"]["track_err_median_m"] == pytest.approx(0.1)
    assert by["overall"]["track_err_median_m"] == pytest.approx(0.55)  # each scenario weighs the same
    assert by["pooled"]["track_err_median_m"] == pytest.approx(0.1)  # nine episodes of ten
    assert by["overall"]["episodes"] == 10 and by["overall"]["scenarios"] == 2
    lo, hi = by["overall"]["track_err_median_m_ci"]
    assert lo <= 0.55 <= hi
    assert "overall_trackable" not in by  # both trackable: the same row


def test_an_untrackable_scenario_is_flagged_in_the_table_and_left_out_of_the_trackable_row():
    eps = [_episode([D] * 100, scenario="cruise"), _episode([D + 3.0] * 100, scenario="leaving_cones")]
    by = summarise_by_scenario(eps, bootstrap=0)
    assert by["overall_trackable"]["track_err_median_m"] == 0.0
    assert by["overall"]["track_err_median_m"] == pytest.approx(1.5)
    text = markdown_table(by)
    assert "| leaving_cones † |" in text and REGISTRY["leaving_cones"].purpose in text
    assert "left behind" in text and "echo lost" in text and "in-beam" not in text  # out of the headline


@pytest.mark.slow
def test_the_flagged_scenarios_are_those_the_oracle_cannot_do():
    """The oracle knows where the leader is: a scenario where it keeps its band less than half
    the time is one no follower can do (validation seeds, not the suite's)."""
    eps = run_suite("oracle", CFG, 5, 1, progress=False, seed_base=VALIDATION_SEED_BASE + 900)
    by = summarise_by_scenario(eps, bootstrap=0)
    for sc in REGISTRY:
        assert (by[sc]["in_band"] < 0.5) == (sc not in TRACKABLE), (sc, by[sc]["in_band"])
        assert REGISTRY[sc].purpose


def _pairs(track_a, track_b, fail_a, fail_b):
    a = [Episode("cruise", s, steps=1, sq_err_all=t ** 2, left_behind=f) for s, (t, f) in enumerate(zip(track_a, fail_a))]
    b = [Episode("cruise", s, steps=1, sq_err_all=t ** 2, left_behind=f) for s, (t, f) in enumerate(zip(track_b, fail_b))]
    return a, b


def test_identical_agents_compare_as_equal():
    rng = np.random.default_rng(0)
    t = rng.uniform(0.02, 0.2, 200)
    f = rng.random(200) < 0.1
    r = paired(*_pairs(t, t, f, f))
    assert r["track_err_ratio"] == 1.0 and r["track_err_ratio_ci"] == pytest.approx((1.0, 1.0))
    assert r["left_behind_diff"] == 0.0 and r["left_behind_mcnemar"] == {"a_only": 0, "b_only": 0, "p": 1.0}
    assert fidelity(r, min_episodes=200)["passes"]
    assert not fidelity(r)["passes"] and f"needs {FIDELITY_EPISODES}" in fidelity(r)["fails"][0]


def test_a_worse_agent_is_told_apart_by_the_paired_statistics():
    rng = np.random.default_rng(1)
    tb = rng.uniform(0.02, 0.2, 300)
    fb = np.zeros(300, bool)
    fa = fb.copy()
    fa[:12] = True  # twelve more episodes left behind, none fewer
    r = paired(*_pairs(1.2 * tb, tb, fa, fb))
    assert r["track_err_ratio"] == pytest.approx(1.2)
    lo, hi = r["track_err_ratio_ci"]
    assert lo == pytest.approx(1.2) and hi == pytest.approx(1.2)  # every pair scaled alike
    assert r["left_behind_mcnemar"]["a_only"] == 12 and r["left_behind_mcnemar"]["p"] == pytest.approx(2 * 0.5 ** 12)
    assert r["left_behind_diff"] == pytest.approx(12 / 300) and r["left_behind_diff_ci"][0] > 0
    verdict = fidelity(r, min_episodes=300)
    assert not verdict["passes"] and any("left behind worse" in f for f in verdict["fails"])
    assert any("ratio interval" in f for f in verdict["fails"])
    assert "| A vs B |" in paired_table({"A vs B": r})


def test_mcnemar_is_exact_and_two_sided():
    a = np.array([True] * 5 + [False] * 20)
    b = np.array([False] * 5 + [True] * 1 + [False] * 19)
    m = mcnemar(a, b)
    assert (m["a_only"], m["b_only"]) == (5, 1)
    assert m["p"] == pytest.approx(2 * (1 + 6) / 2 ** 6)  # P(X <= 1) + P(X >= 5), X ~ Bin(6, 1/2)


def test_episodes_on_different_seeds_are_not_paired():
    a, b = _pairs([0.1, 0.1], [0.1, 0.1], [False] * 2, [False] * 2)
    b[1].seed = 99
    with pytest.raises(PairingError, match="different episodes"):
        paired(a, b)
