"""The robustness suite: the evaluation suite in seeded randomised worlds, on its own seeds."""

import numpy as np

from sonarfollow.evaluation.evaluate import EVAL_SEED_BASE, VALIDATION_SEED_BASE, run_suite
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.robustness import ROBUSTNESS_SEED_BASE, robust_config
from sonarfollow.envs.world import draw_randomization


def _short():
    return load_env_config(overrides={"episode": {"duration_s": 1.2, "scenarios": ["cruise", "room_patrol"]}})


def test_robust_config_turns_randomisation_on_with_the_documented_ranges():
    cfg = _short()
    rob = robust_config(cfg)
    assert not cfg.randomization.enabled and rob.randomization.enabled
    mix = cfg.model_copy(update={"randomization": cfg.randomization.model_copy(update={"nominal_prob": 0.25})})
    assert robust_config(mix).randomization.nominal_prob == 0.0  # a training mix's nominal share stays out
    assert rob.randomization.ranges.battery_v == (10.5, 12.6)
    assert rob.episode == cfg.episode and rob.robot == cfg.robot
    a, b = (draw_randomization(rob, np.random.default_rng(s)) for s in (ROBUSTNESS_SEED_BASE, ROBUSTNESS_SEED_BASE + 1))
    assert a != b


def test_robustness_suite_runs_on_its_own_seeds_deterministically_and_differs_from_nominal():
    assert ROBUSTNESS_SEED_BASE >= VALIDATION_SEED_BASE + 1_000_000 > EVAL_SEED_BASE + 1_000_000  # 1000 seeds × <= 1000 scenarios apart
    cfg = _short()
    rob = run_suite("s-path", cfg, seeds=2, workers=1, progress=False, robustness=True)
    again = run_suite("s-path", cfg, seeds=2, workers=1, progress=False, robustness=True)
    nominal = run_suite("s-path", cfg, seeds=2, workers=1, progress=False)
    assert [e.seed for e in rob] == [ROBUSTNESS_SEED_BASE + k for k in (0, 1, 1000, 1001)]
    assert [e.seed for e in nominal] == [EVAL_SEED_BASE + k for k in (0, 1, 1000, 1001)]
    assert [(e.energy_j, e.trace["fx"]) for e in rob] == [(e.energy_j, e.trace["fx"]) for e in again]
    assert [e.energy_j for e in rob] != [e.energy_j for e in nominal]
