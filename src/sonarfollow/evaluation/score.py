"""How models are chosen: one selection score from a suite summary, and the score and main
metrics of an agent in the nominal and the randomised world (what training keeps candidates by,
and what ``sonarfollow compare`` and ``int8-check`` table)."""

from __future__ import annotations

import math

from sonarfollow.envs.config import EnvConfig
from sonarfollow.envs.robustness import nominal_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.evaluation.evaluate import (VALIDATION_SEED_BASE, run_episode, run_suite, suite,
                                             summarise_by_scenario)

SCORE_FORMULA = "in band − lost − 2·collisions − RMS [m]"
"""What :func:`score` computes, for plots and reports."""


def penalties(summary: dict) -> float:
    """What model selection charges for failures: each lost episode as much as a whole episode
    out of the band, each collision twice that (rates, fractions of the episodes)."""
    return -summary["lost_rate"] - 2.0 * summary["collision_rate"]


def score(summary: dict) -> float:
    """One number to pick the best model by (higher is better): time within the band, minus
    the failure :func:`penalties`, minus the RMS gap error in metres.

    The RMS gap error alone picks the wrong models: it is pooled over the steps where the
    leader is in the beam, so a follower that keeps a receding leader in its beam at 1.5 m
    (``leaving_cones``) pays for it, and one that loses it does not. On the three-seed run of
    the README the old score (−RMS with penalties relative to the S-path controller) kept
    checkpoints that lose the leader in 33–41 % of the suite's episodes where the final ones of
    the same runs lose it in 4–31 %. The rates are bounded and count every episode alike."""
    return summary["in_band"] - rms_or_worst(summary) + penalties(summary)


def rms_or_worst(summary: dict) -> float:
    """The in-beam RMS gap error, or 5 m where it is undefined (the leader never in the beam).
    The selection score keeps it (evaluation v2 left model selection as it was); the tables
    show the tracking error over every step instead (``evaluation/evaluate.py``)."""
    rms = summary["in_beam_rms_m"] if "in_beam_rms_m" in summary else summary["rms_gap_m"]  # or written before v2
    return rms if math.isfinite(rms) else 5.0


def run_suite_with(agent, env_cfg: EnvConfig, seeds: int, base: int = VALIDATION_SEED_BASE):
    """The suite's scenarios on validation seeds for an in-memory agent (serial: it runs inside
    the training loop)."""
    env = SonarFollowEnv(env_cfg)
    return [run_episode(agent, env, sc, sd) for sc, sd in suite(env_cfg, seeds, base)]


WORLD_METRICS = ("track_err_median_m", "left_behind_rate", "in_band", "collision_rate", "lost_rate")
WORLDS = ("nominal", "randomised")


def score_worlds(agent_spec: str, env_cfg: EnvConfig, seeds: int, seed_base: int, workers: int | None = None,
                 progress: bool = True, desc: str = "", agent_kw: dict | None = None,
                 episodes: dict | None = None) -> dict:
    """The selection :func:`score` and :data:`WORLD_METRICS` of an agent on ``seeds`` per scenario
    from ``seed_base``, in the nominal world (``env_cfg``'s randomisation off) and fully
    randomised (``robust_config``), and ``both``: the mean of the two — by which training's
    finalists are chosen and ``sonarfollow compare`` tables configs. ``episodes``: filled with
    each world's episodes (for paired comparisons)."""
    nominal = nominal_config(env_cfg)
    out = {}
    for world in WORLDS:
        eps = run_suite(agent_spec, nominal, seeds, workers, agent_kw, progress=progress, desc=f"{desc} {world}".strip(),
                        robustness=world == "randomised", seed_base=seed_base)
        if episodes is not None:
            episodes[world] = eps
        by = summarise_by_scenario(eps, bootstrap=0)  # the metrics as every table has them: mean over scenarios
        out[world] = {"score": score(by["pooled"]), **{k: by["overall"][k] for k in WORLD_METRICS}}
    out["both"] = {k: (out["nominal"][k] + out["randomised"][k]) / 2 for k in out["nominal"]}
    return out
