"""``sonarfollow bench``: env steps per second, against the floor of bare pymunk work and against
Gymnasium's Pendulum-v1 measured in the same run; optionally the firmware in the loop.

* ``gym.make`` — ``SonarFollow-v0`` through ``gymnasium.make`` (with its default wrappers), one
  env in one process, random actions; ``raw env`` — the same without the wrappers.
* ``floor`` — what one env step costs in pymunk alone: ``substeps`` calls of ``Space.step`` and
  ``2 · n_rays`` ``segment_query_first`` calls on the same world, without our Python around them.
* ``Pendulum-v1`` — ``gymnasium.make("Pendulum-v1")`` stepped the same way: a yardstick that
  moves with the machine, so figures from different (or busy) machines compare as ratios.

Each figure is the median over ``repeats`` timed blocks, interleaved so that drift of a shared
machine hits all alike; ratios are of the medians.
* ``batched xN`` — :class:`~sonarfollow.envs.batch.SonarFollowVectorEnv` with N envs in this
  process: aggregate env steps/s (N per call) and the wall time per env step; the time of one
  batched call is N times that.

The physics core (compiled or the Python reference, ``SONARFOLLOW_CORE``) is named in the header.

``--firmware N`` and ``--suite-workers 1 2`` add the firmware in the loop
(``sonarfollow.agents.firmware_agent.bench_main``: envs/ imports no agent).
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Callable

import gymnasium as gym
import numpy as np

from sonarfollow.envs import ENV_ID, core
from sonarfollow.envs.batch import SonarFollowVectorEnv
from sonarfollow.envs.sonar import RAY_FILTER
from sonarfollow.envs.sonar_follow import SonarFollowEnv

YARDSTICK = "Pendulum-v1"


def _time_env(env, steps: int, seed: int) -> float:
    """Steps per second of a single (not vectorised) env under random actions in its box."""
    space = env.action_space
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, (steps, *space.shape)).astype(space.dtype)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def _time_floor(steps: int, seed: int) -> float:
    env = SonarFollowEnv(scenario="cruise")
    env.reset(seed=seed)
    w = env.world
    space, h = w.space, w.h
    sx, sy, yaw = w.sonar.sensor_pose(w.body, 0)
    r = w.cfg.sonar.max_range_m
    rays = [((sx, sy), (sx + r * math.cos(yaw + a), sy + r * math.sin(yaw + a))) for a in w.sonar.ray_angles] * 2
    n_sub = w.substeps
    query, step = space.segment_query_first, space.step
    t0 = time.perf_counter()
    for _ in range(steps):
        for _ in range(n_sub):
            step(h)
        for a, b in rays:
            query(a, b, 0.0, RAY_FILTER)
    return steps / (time.perf_counter() - t0)


def _time_vector(venv, steps: int, seed: int) -> float:
    """Aggregate env steps per second of a batched env (``num_envs`` env steps per call) under
    random actions; ``steps`` env steps in all (at least one call)."""
    n = venv.num_envs
    calls = max(1, steps // n)
    space = venv.single_action_space
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, (calls, n, *space.shape)).astype(space.dtype)
    venv.reset(seed=seed)
    step = venv.step_each  # autoreset inside; the list infos (what the SB3 adapter uses)
    t0 = time.perf_counter()
    for a in actions:
        step(a)
    return calls * n / (time.perf_counter() - t0)


BATCH_SIZES = (8, 64)
"""Batch sizes timed: 8 (the training default's ``n_envs``) and 64."""


def _batched_candidates() -> dict[str, Callable[[int, int], float]]:
    """Batched envs to time beside the single ones: name -> ``f(steps, seed)`` returning
    aggregate env steps per second (every sub-env's step counted)."""
    out: dict[str, Callable[[int, int], float]] = {}
    for n in BATCH_SIZES:
        venv = SonarFollowVectorEnv(n)
        out[f"batched x{n}"] = lambda steps, seed, venv=venv: _time_vector(venv, steps, seed)
    return out


def run_bench(steps: int = 5000, repeats: int = 5, seed: int = 0) -> dict[str, float]:
    """Median steps/s of every candidate, all measured in this run (see the module doc)."""
    if steps < 1 or repeats < 1:
        raise ValueError(f"bench needs steps >= 1 and repeats >= 1, got steps={steps}, repeats={repeats}")
    made = gym.make(ENV_ID)
    raw = SonarFollowEnv()
    yard = gym.make(YARDSTICK)
    timers: dict[str, Callable[[int, int], float]] = {
        "gym.make": lambda n, s: _time_env(made, n, s),
        "raw env": lambda n, s: _time_env(raw, n, s),
        "floor": _time_floor,
        **_batched_candidates(),
        YARDSTICK: lambda n, s: _time_env(yard, n, s),
    }
    res: dict[str, list[float]] = {name: [] for name in timers}
    for k in range(repeats):  # interleaved, so drift of the machine hits all alike
        for name, timer in timers.items():
            res[name].append(timer(steps, seed + k))
    made.close()
    yard.close()
    return {name: statistics.median(v) for name, v in res.items()}


def main(steps: int, repeats: int, seed: int) -> dict[str, float]:
    med = run_bench(steps, repeats, seed)
    yard = med[YARDSTICK]
    print(f"env steps/s (median of {repeats} x {steps} steps, one process, random actions; "
          f"x {YARDSTICK} = speed relative to {YARDSTICK} in this run; physics core: {core.choice()}):")
    for name, v in med.items():
        extra = ""
        if name.startswith("batched x"):
            n = int(name.removeprefix("batched x"))
            extra = f"   ({1e6 * n / v:8.1f} µs per batched call of {n})"
        print(f"  {name:12s} {v:10.0f} steps/s   {1e6 / v:7.1f} µs/step   {v / yard:6.3f} x {YARDSTICK}{extra}")
    print(f"  gym.make / floor cost ratio: {med['floor'] / med['gym.make']:.2f}x  (goal <= 2x)")
    return med
