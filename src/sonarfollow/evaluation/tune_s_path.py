"""Tune the S-path baseline fairly: a grid over its detection gate, speed cap, hold time and
search, scored on **validation** seeds (never the suite's) with the same score model selection
uses for policies. It stays the source's algorithm; only its free parameters move.

``sonarfollow tune-s-path [--seeds 3] [--write]`` prints the table of every combination and,
with ``--write``, writes the best into ``configs/agents/s_path.yaml`` (comments kept).
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from sonarfollow.evaluation.evaluate import VALIDATION_SEED_BASE, run_episode, suite, summarise
from sonarfollow.agents.s_path import DEFAULT_CONFIG, SPathAgent, SPathConfig, load_s_path_config
from sonarfollow.envs.config import EnvConfig, load_env_config

GRID = {
    "bearing_margin_deg": [5.0, 29.5],         # gate: 12.5° or 37° (the source accepted ~37°)
    "max_speed_m_s": [0.55, 0.8, 1.0],         # the leader drives up to 0.7 m/s
    "hold_s": [0.3, 0.9],
    "single_echo_bearing_deg": [7.5, 15.0, 25.0],
    "search_speed_m_s": [0.25, 0.4],
}


def _score(s: dict) -> float:
    from sonarfollow.evaluation.score import score

    return score(s)


def _evaluate(job: tuple[dict, str, int]) -> tuple[dict, dict]:
    params, env_json, seeds = job
    env_cfg = EnvConfig.model_validate_json(env_json)
    base = load_s_path_config().model_dump()
    agent = SPathAgent(SPathConfig.model_validate({**base, **params}), env_cfg)
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    env = SonarFollowEnv(env_cfg)
    eps = [run_episode(agent, env, sc, sd) for sc, sd in suite(env_cfg, seeds, VALIDATION_SEED_BASE)]
    return params, summarise(eps, bootstrap=0)


def tune(env_cfg: EnvConfig | None = None, seeds: int = 3, grid: dict | None = None,
         workers: int | None = None) -> list[tuple[float, dict, dict]]:
    """Every combination of ``grid`` on ``seeds`` validation seeds per scenario, best first."""
    env_cfg = env_cfg or load_env_config()
    grid = grid or GRID
    combos = [dict(zip(grid, vals)) for vals in itertools.product(*grid.values())]
    jobs = [(c, env_cfg.model_dump_json(), seeds) for c in combos]
    workers = workers or os.cpu_count() or 1
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        results = list(pool.map(_evaluate, jobs))
    return sorted(((_score(s), p, s) for p, s in results), key=lambda r: -r[0])


def write_best(params: dict, path: Path = DEFAULT_CONFIG) -> None:
    """Put ``params`` into the S-path YAML in place, keeping its comments."""
    lines = path.read_text().splitlines()
    for key, value in params.items():
        for i, line in enumerate(lines):
            if line.startswith(f"{key}:"):
                comment = line[line.index("#"):] if "#" in line else ""
                lines[i] = f"{key}: {value}".ljust(30) + comment
                break
        else:
            raise KeyError(f"{key} not in {path}")
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def main(seeds: int, write: bool, env_config: str | None = None) -> int:
    rows = tune(load_env_config(env_config), seeds)
    keys = list(GRID)
    print("| score | " + " | ".join(keys) + " | in-beam RMS [m] | track err p50 [m] | collisions | echo lost |")
    print("|---" * (len(keys) + 5) + "|")
    for sc, p, s in rows:
        print(f"| {sc:.3f} | " + " | ".join(str(p[k]) for k in keys)
              + f" | {s['in_beam_rms_m']:.3f} | {s['track_err_median_m']:.3f} | {100 * s['collision_rate']:.1f} % | "
              f"{100 * s['lost_rate']:.1f} % |")
    best = rows[0][1]
    print(f"best on {seeds} validation seeds per scenario: {best}")
    if write:
        write_best(best)
        print(f"wrote {DEFAULT_CONFIG}")
    return 0
