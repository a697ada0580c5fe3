"""``sonarfollow int8-check``: the perturbed float copies, the floor and the verdict."""

import json

import numpy as np
import pytest
import yaml

from sonarfollow.evaluation.int8_check import check, main, verdict
from sonarfollow.envs.config import ConfigError

from .conftest import N_OBS, random_actor


def test_a_perturbed_actor_is_seeded_small_and_leaves_the_original_alone():
    actor = random_actor((N_OBS, 16, 16, 2), seed=1)
    before = [w.copy() for w in actor.weights]
    a, b, c = actor.perturbed(1e-3, 1), actor.perturbed(1e-3, 1), actor.perturbed(1e-3, 2)
    for w0, wa, wb, wc in zip(actor.weights, a.weights, b.weights, c.weights):
        assert np.array_equal(wa, wb) and not np.array_equal(wa, wc)
        rel = np.abs(wa / w0 - 1)[w0 != 0]
        assert 2e-4 < np.median(rel) < 2e-3 and rel.max() < 1e-2  # |N(0,1)| median 0.67, at 1e-3
    assert all(np.array_equal(w, v) for w, v in zip(actor.weights, before))
    assert not np.array_equal(a.biases[0], actor.biases[0])
    assert all(np.array_equal(w, v) for w, v in zip(actor.perturbed(0.0, 5).weights, actor.weights))
    with pytest.raises(ValueError, match="relative perturbation"):
        actor.perturbed(1.5, 0)


def _s(track, band, coll=0.0, lost=0.0, episodes=180, behind=0.0):
    return {"track_err_median_m": track, "left_behind_rate": behind, "in_band": band, "collision_rate": coll,
            "lost_rate": lost, "episodes": episodes}


def test_the_verdict_fails_only_what_is_worse_than_the_floor():
    one = 1 / 180
    v = verdict({"float": _s(0.100, 0.800, 0.0, 0.05), "int8": _s(0.104, 0.780, 2 * one, 0.02),
                 "perturbed 1": _s(0.101, 0.805, 0.0, 0.05), "perturbed 2": _s(0.099, 0.795, 0.0, 0.05)})
    assert v["track_err_median_m"]["floor"] == pytest.approx(0.03) and v["track_err_median_m"]["int8_change"] == pytest.approx(0.04)
    assert not v["track_err_median_m"]["passes"]  # 4 % worse; the copies moved ±1 %: floor 3 %
    assert v["in_band"]["floor"] == pytest.approx(0.015) and not v["in_band"]["passes"]  # 2 points fewer
    assert v["lost_rate"]["passes"]  # better than float: no failure, however far
    # the copies never collided: the floor is one episode, and int8 collided in two
    assert v["collision_rate"]["floor"] == pytest.approx(one) and not v["collision_rate"]["passes"]
    within = verdict({"float": _s(0.100, 0.800), "int8": _s(0.1025, 0.790, one, one),
                      "perturbed 1": _s(0.101, 0.805), "perturbed 2": _s(0.099, 0.795)})
    assert all(m["passes"] for m in within.values())
    better = verdict({"float": _s(0.1, 0.8), "int8": _s(0.05, 0.9), "perturbed 1": _s(0.1, 0.8)})
    assert all(m["passes"] for m in better.values())
    with pytest.raises(ValueError, match="no perturbed"):
        verdict({"float": _s(0.1, 0.8), "int8": _s(0.1, 0.8)})


def test_int8_check_runs_both_worlds_and_reports(sb3_model_path, tmp_path, capsys):
    env_yaml = tmp_path / "short.yaml"
    env_yaml.write_text(yaml.safe_dump({"episode": {"duration_s": 2.0, "scenarios": ["cruise", "s_curve"]}}))
    out = tmp_path / "check.json"
    rc = main(str(sb3_model_path), 1, 1, 1, str(out), str(env_yaml), "off")
    res = json.loads(out.read_text())
    checked = res.pop("checked")
    assert checked["seeds_per_scenario"] == 1 and checked["perturbations"] == 1 and checked["seed_base"] == 2_000_200
    assert set(res) == {"nominal", "randomised"}
    for world in res.values():
        assert set(world) == {"track_err_median_m", "left_behind_rate", "in_band", "collision_rate", "lost_rate"}
        assert all(len(m["perturbed_changes"]) == 1 and isinstance(m["passes"], bool) for m in world.values())
    failed = [m for w in res.values() for m in w.values() if not m["passes"]]
    assert rc == (1 if failed else 0)
    text = capsys.readouterr().out
    assert "| nominal | track_err_median_m |" in text and "floor" in text
    with pytest.raises(ConfigError, match="perturbations"):
        check(sb3_model_path, perturbations=0)
    with pytest.raises(ConfigError, match="seeds must be an integer in 1..100"):
        check(sb3_model_path, seeds=101)


def test_an_undefined_metric_is_neither_a_pass_nor_a_failure():
    nan = float("nan")
    v = verdict({"float": _s(nan, 0.8), "int8": _s(0.1, 0.8), "perturbed 1": _s(nan, 0.8)})
    assert v["track_err_median_m"]["passes"] is None and v["track_err_median_m"]["float"] is None
    v = verdict({"float": _s(0.1, 0.8), "int8": _s(0.11, 0.8), "perturbed 1": _s(nan, 0.8), "perturbed 2": _s(0.1, 0.8)})
    assert v["track_err_median_m"]["perturbed_changes"][0] is None and v["track_err_median_m"]["floor"] == 0.0
    assert v["track_err_median_m"]["passes"] is False  # the copy that measured something moved nothing
