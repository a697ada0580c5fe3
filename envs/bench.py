"""``sonarfollow bench``: env steps per second against the floor of bare pymunk work.

The floor is what one env step costs in pymunk alone — ``substeps`` calls of ``Space.step``
and ``2 · n_rays`` ``segment_query_first`` calls on the same world — without our Python around
them. Each figure is the median over ``repeats`` timed blocks, all measured in the same run.
"""

from __future__ import annotations

import math
import statistics
import time

import gymnasium as gym
import numpy as np

from sonarfollow.envs import ENV_ID
from sonarfollow.envs.sonar import RAY_FILTER
from sonarfollow.envs.sonar_follow import SonarFollowEnv


def _time_env(env, steps: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, 2)).astype(np.float32)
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


def run_bench(steps: int = 5000, repeats: int = 5, seed: int = 0) -> dict[str, float]:
    made = gym.make(ENV_ID)
    raw = SonarFollowEnv()
    res: dict[str, list[float]] = {"gym.make": [], "raw env": [], "floor": []}
    for k in range(repeats):  # interleaved, so drift of the machine hits all three alike
        res["gym.make"].append(_time_env(made, steps, seed + k))
        res["raw env"].append(_time_env(raw, steps, seed + k))
        res["floor"].append(_time_floor(steps, seed + k))
    return {name: statistics.median(v) for name, v in res.items()}


def main(steps: int, repeats: int, seed: int) -> dict[str, float]:
    med = run_bench(steps, repeats, seed)
    print(f"env steps/s (median of {repeats} x {steps} steps, one process, random actions):")
    for name, v in med.items():
        print(f"  {name:9s} {v:10.0f} steps/s   {1e6 / v:7.1f} µs/step")
    print(f"  gym.make / floor cost ratio: {med['floor'] / med['gym.make']:.2f}x  (goal <= 2x)")
    return med
