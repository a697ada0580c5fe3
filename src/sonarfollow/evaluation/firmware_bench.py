"""``sonarfollow bench --firmware N [--suite-workers 1 2]``: how fast the firmware runs in the
loop (simavr), per episode and over the whole suite."""

from __future__ import annotations

import resource
import statistics
import time

from sonarfollow.agents.firmware_agent import FirmwareAgent
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.evaluation.evaluate import EVAL_SEED_BASE, run_episode, run_suite


def _cpu_s() -> tuple[float, float]:
    """CPU seconds of this process, and of its waited-for children (the harnesses)."""
    return tuple(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                   resource.getrusage(resource.RUSAGE_CHILDREN)))


def bench_firmware(episodes: int = 3, suite_workers: tuple[int, ...] = (), seed: int = 0,
                   elf: str | None = None) -> dict[str, float]:
    """Wall seconds per full-length episode of the firmware in the loop (median over
    ``episodes``, one harness per episode as in the evaluation), and of the whole evaluation
    suite of the firmware agent for each worker count in ``suite_workers``."""
    if episodes < 1:
        raise ValueError(f"firmware bench needs episodes >= 1, got {episodes}")
    if any(w < 1 for w in suite_workers):
        raise ValueError(f"suite worker counts must be >= 1, got {list(suite_workers)}")
    cfg = load_env_config()
    env = SonarFollowEnv(cfg)
    agent = FirmwareAgent(cfg, elf=elf)
    scenarios = cfg.episode.scenarios
    walls, cpus, harness_cpus, sim_s = [], [], [], []
    try:
        for k in range(episodes):
            t0, (py0, h0) = time.perf_counter(), _cpu_s()
            # run_episode ends with end_episode, which waits for the harness: its CPU time is counted
            ep = run_episode(agent, env, scenarios[k % len(scenarios)], EVAL_SEED_BASE + seed + k)
            walls.append(time.perf_counter() - t0)
            py1, h1 = _cpu_s()
            cpus.append(py1 - py0 + h1 - h0)
            harness_cpus.append(h1 - h0)
            sim_s.append(ep.steps * cfg.timing.control_period_s)
    finally:
        agent.close()
    out = {"episode_s": float(cfg.episode.duration_s), "wall_per_episode_s": statistics.median(walls),
           "cpu_per_episode_s": statistics.median(cpus),
           "harness_cpu_per_episode_s": statistics.median(harness_cpus),
           "sim_per_wall": statistics.median(s / w for s, w in zip(sim_s, walls))}
    spec = f"firmware:{elf}" if elf else "firmware"
    for w in suite_workers:
        t0 = time.perf_counter()
        eps = run_suite(spec, cfg, workers=w, progress=False)
        out[f"suite_{len(eps)}_episodes_{w}_workers_s"] = time.perf_counter() - t0
    return out


def bench_main(episodes: int, suite_workers: tuple[int, ...] = (), seed: int = 0) -> dict[str, float]:
    """Print ``bench_firmware``'s figures (the bench's firmware part)."""
    n = max(episodes, 1)
    fw = bench_firmware(n, suite_workers, seed)
    print(f"firmware in the loop (simavr, one harness per episode; median of {n}):")
    print(f"  {fw['wall_per_episode_s']:.2f} s wall per {fw['episode_s']:.0f}-s episode "
          f"({fw['sim_per_wall']:.1f}x real time)  (goal <= 1.5 s); "
          f"{fw['cpu_per_episode_s']:.2f} s CPU, of it {fw['harness_cpu_per_episode_s']:.2f} s in the harness")
    for w in suite_workers:
        key = next(k for k in fw if k.startswith("suite_") and k.endswith(f"_{w}_workers_s"))
        print(f"  whole suite ({key.split('_')[1]} episodes), {w} worker(s): {fw[key]:.1f} s wall")
    return fw
