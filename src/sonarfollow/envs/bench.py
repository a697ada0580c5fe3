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
* ``batched xN`` — what a user's ``gymnasium.make_vec("SonarFollow-v0", num_envs=N,
  vectorization_mode="vector_entry_point")`` gives (:class:`~sonarfollow.envs.batch.SonarFollowVectorEnv`,
  its ``step`` with Gymnasium's dict infos), N envs in this process: aggregate env steps/s (N per
  call) and the wall time per env step; the time of one batched call is N times that.
  ``list infos`` is the same batch's ``step_each`` (the infos as the single env's dicts, what the
  stable-baselines3 adapter steps): the difference is the price of Gymnasium's info arrays.
* ``batched xN in 2 proc`` — two worker processes (started once, before the timing), each with
  its own batch of N/2 envs, released together by a barrier: the aggregate is all the env
  steps of both over the wall time from the release to the last one's end (what a training job
  with one batch per core gets, given two free cores).

The physics core (compiled or the Python reference, ``SONARFOLLOW_CORE``) is named in the header.

``--firmware N`` and ``--suite-workers 1 2`` add the firmware in the loop
(``sonarfollow.evaluation.firmware_bench``: envs/ imports no agent).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import statistics
import time
from typing import Callable

import gymnasium as gym
import numpy as np

from sonarfollow.envs import ENV_ID, core, register_envs
from sonarfollow.envs.sonar import RAY_FILTER
from sonarfollow.envs.sonar_follow import SonarFollowEnv

YARDSTICK = "Pendulum-v1"


def make_vec(num_envs: int):
    """The batched env as a user builds it: through Gymnasium's registry."""
    register_envs()
    return gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")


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


def _time_vector(venv, steps: int, seed: int, list_infos: bool = False) -> float:
    """Aggregate env steps per second of a batched env (``num_envs`` env steps per call) under
    random actions; ``steps`` env steps in all (at least one call): its public ``step``, or
    ``step_each`` with ``list_infos``."""
    n = venv.num_envs
    calls = max(1, steps // n)
    space = venv.single_action_space
    rng = np.random.default_rng(seed)
    actions = rng.uniform(space.low, space.high, (calls, n, *space.shape)).astype(space.dtype)
    venv.reset(seed=seed)
    step = venv.unwrapped.step_each if list_infos else venv.step  # autoreset inside
    t0 = time.perf_counter()
    for a in actions:
        step(a)
    return calls * n / (time.perf_counter() - t0)


BATCH_SIZES = (8, 64)
"""Batch sizes timed: 8 (the training default's ``n_envs``) and 64."""


PROCESSES = 2
"""Worker processes of the multi-process batched candidate (one batch per core of this machine)."""

_worker: dict = {}


def _worker_init(num_envs: int, barrier) -> None:
    _worker["num_envs"] = num_envs  # the envs are built in the first block: an error there reaches the caller
    _worker["barrier"] = barrier


def _worker_block(args: tuple[int, int]) -> tuple[float, float, int]:
    """One timed block in a worker: (start, end, env steps); starts when every worker is ready."""
    steps, seed = args
    if "venv" not in _worker:
        _worker["venv"] = make_vec(_worker["num_envs"])
    venv = _worker["venv"]
    n = venv.num_envs
    calls = max(1, steps // n)
    space = venv.single_action_space
    actions = np.random.default_rng(seed).uniform(space.low, space.high, (calls, n, *space.shape)).astype(space.dtype)
    venv.reset(seed=seed)
    _worker["barrier"].wait(timeout=BARRIER_TIMEOUT_S)  # a worker that died breaks it for the other
    t0 = time.perf_counter()  # CLOCK_MONOTONIC: one clock for every process of the machine
    for a in actions:
        venv.step(a)
    return t0, time.perf_counter(), calls * n


BARRIER_TIMEOUT_S = 120.0
"""How long a worker waits for the others at the start of a timed block."""


class ProcessBatches:
    """``processes`` worker processes, each with a batch of ``num_envs // processes`` envs; a
    timed block runs in all at once (a barrier releases them together)."""

    def __init__(self, num_envs: int, processes: int = PROCESSES):
        if processes < 1 or num_envs < processes or num_envs % processes:
            raise ValueError(f"{num_envs} envs do not split evenly over {processes} processes")
        ctx = mp.get_context("spawn")
        self.processes = processes
        self._barrier = ctx.Barrier(processes)
        self._pool = ctx.Pool(processes, initializer=_worker_init, initargs=(num_envs // processes, self._barrier))
        self.time(processes * num_envs, 0)  # every worker started and warm before any timing of this run

    def time(self, steps: int, seed: int) -> float:
        """Aggregate env steps per second of ``steps`` env steps in all, split over the processes."""
        per = max(1, steps // self.processes)
        blocks = self._pool.map(_worker_block, [(per, seed + 1000 * k) for k in range(self.processes)], chunksize=1)
        start, end = min(b[0] for b in blocks), max(b[1] for b in blocks)
        return sum(b[2] for b in blocks) / (end - start)

    def close(self) -> None:
        self._pool.close()
        self._pool.join()


def _batched_candidates(processes: bool = True) -> tuple[dict[str, Callable[[int, int], float]], list]:
    """Batched envs to time beside the single ones: name -> ``f(steps, seed)`` returning
    aggregate env steps per second (every sub-env's step counted), and what to close after."""
    out: dict[str, Callable[[int, int], float]] = {}
    for n in BATCH_SIZES:
        venv = make_vec(n)
        out[f"batched x{n}"] = lambda steps, seed, venv=venv: _time_vector(venv, steps, seed)
    out[f"batched x{n}, list infos"] = lambda steps, seed, venv=venv: _time_vector(venv, steps, seed, list_infos=True)
    closers = []
    if processes:
        n = BATCH_SIZES[-1]
        pb = ProcessBatches(n)
        out[f"batched x{n} in {pb.processes} proc"] = pb.time
        closers.append(pb)
    return out, closers


def run_bench(steps: int = 5000, repeats: int = 5, seed: int = 0, processes: bool = True) -> dict[str, float]:
    """Median steps/s of every candidate, all measured in this run (see the module doc);
    ``processes``: the multi-process batched candidate too."""
    if steps < 1 or repeats < 1:
        raise ValueError(f"bench needs steps >= 1 and repeats >= 1, got steps={steps}, repeats={repeats}")
    made = gym.make(ENV_ID)
    raw = SonarFollowEnv()
    yard = gym.make(YARDSTICK)
    batched, closers = _batched_candidates(processes)
    timers: dict[str, Callable[[int, int], float]] = {
        "gym.make": lambda n, s: _time_env(made, n, s),
        "raw env": lambda n, s: _time_env(raw, n, s),
        "floor": _time_floor,
        **batched,
        YARDSTICK: lambda n, s: _time_env(yard, n, s),
    }
    res: dict[str, list[float]] = {name: [] for name in timers}
    try:
        for k in range(repeats):  # interleaved, so drift of the machine hits all alike
            for name, timer in timers.items():
                # the batched candidates: 8x the steps (the same count of batched calls as of single steps)
                n = steps * 8 if name.startswith("batched") else steps
                res[name].append(timer(n, seed + k))
    finally:
        for c in closers:
            c.close()
        made.close()
        yard.close()
    return {name: statistics.median(v) for name, v in res.items()}


def main(steps: int, repeats: int, seed: int, processes: bool = True) -> dict[str, float]:
    med = run_bench(steps, repeats, seed, processes)
    yard = med[YARDSTICK]
    print(f"env steps/s (median of {repeats} x {steps} steps, batched: {8 * steps} env steps; random actions; "
          f"x {YARDSTICK} = speed relative to {YARDSTICK} in this run; physics core: {core.choice()}):")
    for name, v in med.items():
        extra = ""
        if name.startswith("batched x") and "proc" not in name:
            n = int(name.removeprefix("batched x").split(",")[0])
            extra = f"   ({1e6 * n / v:8.1f} µs per batched call of {n})"
        elif "proc" in name:
            extra = "   (aggregate of both processes, wall time)"
        print(f"  {name:25s} {v:10.0f} steps/s   {1e6 / v:7.1f} µs/step   {v / yard:6.3f} x {YARDSTICK}{extra}")
    print(f"  gym.make / floor cost ratio: {med['floor'] / med['gym.make']:.2f}x  (goal <= 2x)")
    best = max(v for name, v in med.items() if name.startswith("batched") and "list infos" not in name)
    print(f"  goals (issue 15): gym.make >= 0.5 x {YARDSTICK}: {med['gym.make'] / yard:.3f}; "
          f"batched >= 100,000 env steps/s aggregate: {best:,.0f}")
    return med
