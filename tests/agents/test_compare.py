"""``sonarfollow compare``: configs' runs on validation seeds, never the suite's."""

import pytest

from sonarfollow.evaluation import compare as cmp
from sonarfollow.evaluation.evaluate import EVAL_SEED_BASE, VALIDATION_SEED_BASE
from sonarfollow.envs.robustness import ROBUSTNESS_SEED_BASE
from sonarfollow.export.actor import DEFAULT_MODEL
from sonarfollow.common.jsonio import read_json
from tests.test_jsonio import strict_loads


@pytest.mark.slow
def test_compare_scores_each_run_in_both_worlds_on_validation_seeds(tmp_path, capsys):
    assert cmp.SEED_BASE not in (EVAL_SEED_BASE, ROBUSTNESS_SEED_BASE) and cmp.SEED_BASE >= VALIDATION_SEED_BASE + 6
    out = tmp_path / "cmp.json"
    assert cmp.main([f"shipped={DEFAULT_MODEL}", f"again={DEFAULT_MODEL},{DEFAULT_MODEL}"], seeds=1, workers=1,
                    out=str(out)) == 0
    strict_loads(out.read_text())  # what jq or JSON.parse take
    res = read_json(out)
    one = res["shipped"][str(DEFAULT_MODEL)]
    assert set(one) == {"nominal", "randomised", "both"} and one["nominal"] != one["randomised"]  # two different worlds
    assert one["both"]["score"] == (one["nominal"]["score"] + one["randomised"]["score"]) / 2
    assert res["again"][str(DEFAULT_MODEL)] == one  # seeded: the same figures again
    printed = capsys.readouterr().out
    assert "| shipped (1) | nominal |" in printed and "| again (1) | randomised |" in printed and "| again (1) | both |" in printed


@pytest.mark.slow
def test_groups_of_one_run_are_compared_episode_by_episode(tmp_path, capsys):
    import pytest

    from sonarfollow.envs.config import ConfigError

    out = tmp_path / "cmp.json"
    assert cmp.main(["s-path=s-path", f"shipped={DEFAULT_MODEL}"], seeds=1, workers=1, out=str(out)) == 0
    res = read_json(out)
    pair = res["paired"]["shipped vs s-path"]
    assert set(pair) == {"nominal", "randomised"}
    for world in pair.values():
        assert world["episodes"] == 9 and len(world["track_err_ratio_ci"]) == 2
        assert set(world["left_behind_mcnemar"]) == {"a_only", "b_only", "p"}
    assert "Paired, nominal world" in capsys.readouterr().out
    with pytest.raises(ConfigError, match="paired"):
        cmp.parse_groups(["paired=s-path"])
