"""The fixed evaluation suite: every leader scenario × N held-out seeds, and its metrics.

Metric definitions (also in the README), the headline first:

* ``track_err_median_m``, ``track_err_mean_m`` — the *tracking error*: per episode, the RMS of
  (true gap − d_safe) over **every** control step (leader in the beam or not); across episodes
  their median and their mean. A per-episode figure, summarised by its median, is steady: one
  episode whose gap ran away cannot carry the whole suite, as it carries a pooled RMS.
* ``left_behind_rate`` — fraction of episodes in which the true gap exceeds d_safe +
  ``LEFT_BEHIND_M`` (1.5 m) for ``LOST_AFTER_S`` (2 s) on end: the user-visible failure, "it
  is no longer following" (whatever the sensors say). It counts from the first step the gap
  is within that margin (a leader that starts farther away, ``absent_then_appearing``, is being
  approached, not left); a follower that never gets that close is left behind if its gap ends
  the episode beyond the margin for 2 s. Counted from the first step instead, as issue 29
  words it, 72 % of the shipped policy's nominal ``absent_then_appearing`` episodes would be
  "left behind" while every one of them ends at d_safe.
* ``lost_rate`` — shown as *echo lost*: fraction of episodes in which the leader, once echoed,
  gives no echo for ``LOST_AFTER_S`` on end — or never echoes at all (a follower that never
  acquires the leader has lost it from the start). "Echoed": some module's reading is an echo
  off the leader (what the sensors returned, ``info["leader_visible"]``). It counts echo
  contact, not tracking: an agent that ignores the sonars may lose the echo and stay behind.
* ``in_band`` — fraction of all steps with |gap − d_safe| ≤ 5 cm.
* ``collision_rate`` — fraction of episodes that end in a contact.
* ``echo_frac`` — fraction of all steps in which the leader is echoed.
* ``reacquire_median_s``, ``reacquire_p90_s`` — over every loss (a run of at least
  ``LOSS_MIN_PERIODS`` periods without an echo off the leader, after it was first echoed), the
  time until it is echoed again; a loss that lasts to the episode's end counts as never
  reacquired (∞).
* ``dduty`` — mean over steps of ½(|Δduty_L| + |Δduty_R|).
* ``energy_j`` — electrical energy drawn by both motors per episode, mean [J].
* ``in_beam_rms_m`` (``metrics.json`` only, out of every table) — RMS of (gap − d_safe) over
  the steps where the leader is in the beam (some sonar ray reaches it, noise-free geometry),
  pooled over episodes. It rewards losing the leader (the steps away from it do not count), so
  it is no headline; training's model-selection score still reads it (``evaluation.score.score``).

Scenarios come first: :func:`summarise_by_scenario` gives one summary per scenario, then
``overall``, the **mean over scenarios** of the per-scenario figures (each scenario weighs the
same; its interval from a bootstrap stratified by scenario), ``overall_trackable``, the same over
the scenarios an agent can do (``envs.scenarios.TRACKABLE``: the oracle keeps its band < 50 % of
the time in the others, which test the search, not the tracking), and ``pooled``, every episode
as one sample (what training's selection score reads). The overall reacquire times are the
quantiles of every loss of the rows' episodes (a mean of per-scenario quantiles would count a
scenario without a loss as 0 s).

Every summary carries a 95 % bootstrap interval per metric (episodes resampled with
replacement, ``BOOTSTRAP_RESAMPLES`` times, seeded): two agents whose intervals overlap are not
told apart by the suite.

Seeds: episode k of scenario i uses ``EVAL_SEED_BASE + 1000·i + k``; training uses seeds below
``EVAL_SEED_BASE``, so the suite is always held out. The robustness suite (``robustness=True``)
runs the same scenarios in seeded randomised worlds (``envs.robustness``) on
``ROBUSTNESS_SEED_BASE`` (3,000,000+) seeds. Picking the best model while training
runs the same scenarios on ``VALIDATION_SEED_BASE`` seeds, apart from both: the suite's
figures are never the ones a model was chosen by.

``metrics.json`` (:func:`write_results`: the agent, its summaries per scenario and overall, every
episode) is strict JSON (``sonarfollow.common.jsonio``): a reacquire time never reached (∞) and an
undefined RMS gap error (no step with the leader in the beam: NaN) are written ``null``, and
:func:`sonarfollow.common.jsonio.read_json` reads them back as ∞ and NaN.
"""

from __future__ import annotations

import math
import os
import pickle
import warnings
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sonarfollow.envs.config import ConfigError, EnvConfig, load_env_config
from sonarfollow.envs.robustness import ROBUSTNESS_SEED_BASE, robust_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv
from sonarfollow.common.jsonio import check_output_dir, write_json

EVAL_SEED_BASE = 1_000_000
VALIDATION_SEED_BASE = 2_000_000
"""Validation seeds, per scenario: + 0..49 the periodic evaluation during training, + 50..99 its
finalists' (:func:`sonarfollow.training.train.choose_finalist`), + 100..199 ``sonarfollow compare``,
+ 200..299 ``sonarfollow int8-check``, + 300..399 ``sonarfollow sensitivity``, + 400..599 ``sonarfollow
fidelity`` (``evaluation/fidelity.py``), + 900..904 the test that the flagged scenarios are the oracle's failures."""
FINALIST_SEED_BASE = VALIDATION_SEED_BASE + 50
COMPARE_SEED_BASE = VALIDATION_SEED_BASE + 100
FLOOR_SEED_BASE = VALIDATION_SEED_BASE + 200
SENSITIVITY_SEED_BASE = VALIDATION_SEED_BASE + 300
DEFAULT_SEEDS = 20
"""Seeds per scenario of the final suite (9 scenarios: 180 episodes)."""
LOST_AFTER_S = 2.0
LEFT_BEHIND_M = 1.5
"""An episode is *left behind* when its true gap exceeds d_safe + this for ``LOST_AFTER_S`` on end."""
LOSS_MIN_PERIODS = 3
"""A run of missing leader echoes this long (0.18 s) is a loss; shorter is a dropout."""
BOOTSTRAP_RESAMPLES = 1000
METRICS = ("track_err_median_m", "track_err_mean_m", "left_behind_rate", "lost_rate", "in_band", "collision_rate",
           "echo_frac", "reacquire_median_s", "reacquire_p90_s", "dduty", "energy_j", "in_beam_rms_m")
"""Every summary metric (each with its ``_ci``)."""
TABLE_METRICS = METRICS[:-1]
"""The columns of every table: the in-beam RMS stays in ``metrics.json`` only."""
RATES = ("left_behind_rate", "lost_rate", "in_band", "collision_rate", "echo_frac")
"""Fractions, shown in %."""
HEADERS = {"track_err_median_m": "track err p50 [m]", "track_err_mean_m": "track err mean [m]",
           "left_behind_rate": "left behind", "lost_rate": "echo lost", "in_band": "in ±5 cm",
           "collision_rate": "collisions", "echo_frac": "echoed", "reacquire_median_s": "reacquire p50 [s]",
           "reacquire_p90_s": "reacquire p90 [s]", "dduty": "mean |Δduty|", "energy_j": "energy [J]",
           "in_beam_rms_m": "in-beam RMS [m]"}
OVERALL = ("overall", "overall_trackable", "pooled", "feasible", "infeasible")
"""The rows of :func:`summarise_by_scenario` that are no scenario."""


@dataclass
class Episode:
    scenario: str
    seed: int
    steps: int = 0
    in_range: int = 0
    echoed: int = 0
    reacquire_s: list = field(default_factory=list)
    """Per loss, the time to the next echo off the leader [s] (inf: not within the episode)."""
    sq_err: float = 0.0
    """Sum of (gap − d_safe)² over the steps with the leader in the beam."""
    sq_err_all: float = 0.0
    """Sum of (gap − d_safe)² over every step."""
    in_band: int = 0
    collision: bool = False
    lost: bool = False
    left_behind: bool = False
    final_gap_m: float = math.nan
    dduty: float = 0.0
    energy_j: float = 0.0
    leader_peak_m_s: float = 0.0
    """The leader's fastest speed over the episode [m/s]."""
    robot_top_m_s: float | None = None
    """This episode's follower's straight-line top speed (``World.top_speed_m_s``) [m/s]."""
    trace: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    """What the agent reports of itself (the firmware: cycles per inference and step)."""

    @property
    def feasible(self) -> bool:
        """Whether this robot could physically follow: the leader never outran its top speed."""
        return self.robot_top_m_s is None or self.leader_peak_m_s <= self.robot_top_m_s

    @property
    def track_err_m(self) -> float:
        """The episode's tracking error: RMS of (gap − d_safe) over every step."""
        return math.sqrt(self.sq_err_all / self.steps) if self.steps else math.nan


def check_seeds(command: str, seeds, most: int = 100) -> None:
    """A command's seeds per scenario: an integer in 1..``most`` (its block of validation seeds)."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= most:
        raise ConfigError(f"{command}: seeds must be an integer in 1..{most} (its block of validation seeds), "
                          f"got {seeds!r}")


def suite(env_cfg: EnvConfig, seeds_per_scenario: int, base: int = EVAL_SEED_BASE) -> list[tuple[str, int]]:
    if not 0 < seeds_per_scenario <= 1000:
        raise ValueError(f"seeds per scenario must be in 1..1000, got {seeds_per_scenario}")
    return [(sc, base + 1000 * i + k)
            for i, sc in enumerate(env_cfg.episode.scenarios) for k in range(seeds_per_scenario)]


class Recorder:
    """An episode's metrics, accumulated step by step from the env's ``info`` and the action
    applied: :func:`run_episode` feeds it, and so can a test with hand-made steps."""

    TRACE = ("t", "gap", "visible", "echo", "fx", "fy", "lx", "ly", "dl", "dr")

    def __init__(self, scenario: str, seed: int, cfg: EnvConfig):
        self.ep = Episode(scenario, seed)
        self.d_safe, self.band = cfg.reward.safety_distance_m, cfg.reward.band_m
        self.period = cfg.timing.control_period_s
        self.run_steps = int(round(LOST_AFTER_S / self.period))
        self.seen, self.unseen_run, self.behind_run = False, 0, 0
        self.near = False
        """Whether the gap has been within d_safe + LEFT_BEHIND_M yet (left behind counts from then)."""
        self.prev = np.zeros(2)
        self.trace: dict[str, list] = {k: [] for k in self.TRACE}

    def step(self, info: dict, action) -> None:
        ep, action = self.ep, np.asarray(action, dtype=np.float64)
        gap, vis, in_beam = info["gap_m"], info["leader_visible"], info["leader_in_beam"]
        err2 = (gap - self.d_safe) ** 2
        ep.steps += 1
        ep.sq_err_all += err2
        if in_beam:
            ep.in_range += 1
            ep.sq_err += err2
        ep.echoed += vis
        if vis and self.seen and self.unseen_run >= LOSS_MIN_PERIODS:
            ep.reacquire_s.append(self.unseen_run * self.period)
        ep.in_band += abs(gap - self.d_safe) <= self.band
        ep.collision |= info["collision"]
        ep.dduty += 0.5 * float(np.abs(action - self.prev).sum())
        ep.energy_j += info["energy_j"]
        self.prev = action
        self.seen |= vis
        self.unseen_run = 0 if vis else self.unseen_run + 1
        ep.lost |= self.seen and self.unseen_run >= self.run_steps
        far = gap > self.d_safe + LEFT_BEHIND_M
        self.near |= not far
        self.behind_run = self.behind_run + 1 if far else 0
        ep.left_behind |= self.near and self.behind_run >= self.run_steps
        ep.final_gap_m = float(gap)
        lv = info.get("leader_velocity")  # (v_x, v_y, ω), world frame (hand-made steps may lack it)
        if lv is not None:
            ep.leader_peak_m_s = max(ep.leader_peak_m_s, math.hypot(lv[0], lv[1]))
        for k, v in zip(self.trace, (info["t_s"], gap, in_beam, vis, *info["follower_pose"][:2],
                                     *info["leader_pose"][:2], *action)):
            self.trace[k].append(float(v))

    def finish(self) -> Episode:
        ep = self.ep
        ep.lost |= not self.seen  # never acquired
        ep.left_behind |= self.behind_run >= self.run_steps  # never came near, and still far at the end
        if self.seen and self.unseen_run >= LOSS_MIN_PERIODS:
            ep.reacquire_s.append(math.inf)  # lost to the end
        ep.trace = self.trace
        return ep


def run_episode(agent, env: SonarFollowEnv, scenario: str, seed: int) -> Episode:
    obs, info = env.reset(seed=seed, options={"scenario": scenario})
    agent.reset()
    observe = getattr(agent, "observe", None)  # agents that need more than the observation
    rec = Recorder(scenario, seed, env.cfg)
    rec.ep.robot_top_m_s = env.world.top_speed_m_s()
    done = False
    while not done:
        if observe is not None:
            observe(info)
        action = np.clip(np.asarray(agent.act(obs), dtype=np.float64), -1, 1)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
        rec.step(info, action)
    ep = rec.finish()
    end = getattr(agent, "end_episode", None)  # an agent with a process of its own (the firmware's harness)
    if end is not None:
        ep.extra = end()
    return ep


def _columns(eps: list[Episode]) -> dict[str, np.ndarray]:
    """Per-episode values as arrays, so that resamples are index operations."""
    col = lambda f: np.array([f(e) for e in eps], dtype=float)  # noqa: E731
    return {"steps": col(lambda e: e.steps), "in_range": col(lambda e: e.in_range), "sq_err": col(lambda e: e.sq_err),
            "track_err": col(lambda e: e.track_err_m), "left_behind": col(lambda e: e.left_behind),
            "in_band": col(lambda e: e.in_band), "collision": col(lambda e: e.collision), "lost": col(lambda e: e.lost),
            "echoed": col(lambda e: e.echoed), "dduty": col(lambda e: e.dduty), "energy_j": col(lambda e: e.energy_j)}


def _point(c: dict[str, np.ndarray], reacq: list[list[float]], idx: np.ndarray) -> dict[str, float]:
    steps, in_range = c["steps"][idx].sum(), c["in_range"][idx].sum()
    times = [t for i in idx for t in reacq[i]]
    return {
        "track_err_median_m": float(np.median(c["track_err"][idx])),
        "track_err_mean_m": float(c["track_err"][idx].mean()),
        "left_behind_rate": c["left_behind"][idx].mean(),
        "lost_rate": c["lost"][idx].mean(),
        "in_band": c["in_band"][idx].sum() / steps,
        "collision_rate": c["collision"][idx].mean(),
        "echo_frac": c["echoed"][idx].sum() / steps,
        "reacquire_median_s": float(np.percentile(times, 50, method="lower")) if times else 0.0,
        "reacquire_p90_s": float(np.percentile(times, 90, method="higher")) if times else 0.0,
        "dduty": c["dduty"][idx].sum() / steps,
        "energy_j": c["energy_j"][idx].mean(),
        "in_beam_rms_m": math.sqrt(c["sq_err"][idx].sum() / in_range) if in_range else math.nan,
    }


def interval(vals: np.ndarray) -> tuple[float, float]:
    """The 95 % percentile interval of bootstrap draws, by order statistics (no interpolation:
    a bound may be ∞, a loss never reacquired); NaN draws (an undefined metric) left out."""
    vals = np.asarray(vals, dtype=float)
    vals = vals[~np.isnan(vals)]
    if not len(vals):
        return (math.nan, math.nan)
    return (float(np.percentile(vals, 2.5, method="lower")), float(np.percentile(vals, 97.5, method="higher")))


def _summary(eps: list[Episode], bootstrap: int, seed: int) -> tuple[dict, np.ndarray | None]:
    """The point summary of ``eps`` and its bootstrap draws (``bootstrap`` × ``METRICS``)."""
    c, reacq = _columns(eps), [e.reacquire_s for e in eps]
    out: dict = _point(c, reacq, np.arange(len(eps)))
    out["episodes"] = len(eps)
    if not bootstrap or len(eps) < 2:
        return out, None
    rng = np.random.default_rng(seed)
    draws = [_point(c, reacq, rng.integers(0, len(eps), len(eps))) for _ in range(bootstrap)]
    return out, np.array([[d[m] for m in METRICS] for d in draws], dtype=float)


def _with_intervals(out: dict, draws: np.ndarray | None) -> dict:
    if draws is not None:
        for j, m in enumerate(METRICS):
            out[f"{m}_ci"] = interval(draws[:, j])
    return out


def summarise(eps: list[Episode], bootstrap: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> dict[str, float]:
    """Every metric over ``eps`` pooled as one sample, with ``<metric>_ci`` = (2.5 %, 97.5 %) of
    ``bootstrap`` resamples of the episodes (0: none)."""
    return _with_intervals(*_summary(eps, bootstrap, seed))


def _mean_over(points: list[dict], draws: list[np.ndarray | None], n: int) -> dict:
    """The mean over scenarios of their figures (NaN ones, undefined, left out), and its
    interval from the scenarios' own draws (resampled within each: a stratified bootstrap)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a metric undefined in every scenario: NaN
        out: dict = {m: float(np.nanmean([p[m] for p in points])) for m in METRICS}
        out["episodes"], out["scenarios"] = n, len(points)
        if draws and all(d is not None for d in draws):
            out = _with_intervals(out, np.nanmean(np.stack(draws), axis=0))  # scenarios × draws × metrics
    return out


def summarise_by_scenario(eps: list[Episode], bootstrap: int = BOOTSTRAP_RESAMPLES) -> dict[str, dict[str, float]]:
    """Per scenario first, then ``overall`` (the mean over scenarios, each weighing the same),
    ``overall_trackable`` (over :data:`~sonarfollow.envs.scenarios.TRACKABLE` scenarios only,
    when some others are here) and ``pooled`` (every episode as one sample)."""
    from sonarfollow.envs.scenarios import TRACKABLE

    out, draws = {}, {}
    for i, sc in enumerate(dict.fromkeys(e.scenario for e in eps)):  # independent resamples per scenario
        point, d = _summary([e for e in eps if e.scenario == sc], bootstrap, i)
        out[sc] = _with_intervals(dict(point), d)
        # a scenario of one episode resamples to itself
        draws[sc] = d if d is not None or not bootstrap else np.tile([point[m] for m in METRICS], (bootstrap, 1))
    scs = list(out)
    out["overall"] = _mean_over([out[s] for s in scs], [draws[s] for s in scs], len(eps))
    trackable = [s for s in scs if s in TRACKABLE]
    if trackable and len(trackable) < len(scs):
        out["overall_trackable"] = _mean_over([out[s] for s in trackable], [draws[s] for s in trackable],
                                              sum(out[s]["episodes"] for s in trackable))
    out["pooled"] = summarise(eps, bootstrap)
    feasible = [e for e in eps if e.feasible]
    if len(feasible) < len(eps):  # some leader outran its robot: those apart (every episode pooled)
        if feasible:
            out["feasible"] = summarise(feasible, bootstrap)
        out["infeasible"] = summarise([e for e in eps if not e.feasible], bootstrap)
    for row in ("overall", "overall_trackable") if len(scs) > 1 else ():
        if row in out:  # reacquire times: quantiles of every loss, not a mean of quantiles (0 s where none)
            pool = out["pooled"] if row == "overall" else summarise([e for e in eps if e.scenario in trackable],
                                                                     bootstrap)
            out[row].update({k: pool[k] for k in pool if k.startswith("reacquire")})
    return out


# -- running the suite, possibly in parallel ------------------------------------------------------
_WORKER: dict = {}


def _init_pool_worker(parent_pid: int, *args) -> None:
    """A pool worker: dies with its parent; an error building the agent is kept and raised by
    the first episode, so it reaches the parent as the exception itself (the same line the
    serial path prints), not as a broken pool."""
    from sonarfollow.common.children import die_with_parent

    die_with_parent(parent_pid)
    try:
        _init_worker(*args)
    except Exception as exc:  # noqa: BLE001 — handed over to the parent as is
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001 — an exception that does not pickle goes as its message
            exc = RuntimeError(str(exc))
        _WORKER["error"] = exc


def check_fits(agent, env: SonarFollowEnv) -> None:
    """A model agent whose actor does not take the env's observation is refused by name."""
    actor = getattr(agent, "actor", None)
    n_obs = env.observation_space.shape[0]
    if actor is not None and actor.sizes[0] - getattr(agent, "extra_inputs", 0) != n_obs:
        from sonarfollow.export.actor import ModelError

        raise ModelError(f"{actor.source or 'the model'} takes {actor.sizes[0]} observation values; this env "
                         f"config gives {n_obs} (sonar history, previous action): evaluate it with the env "
                         f"config it was trained on")


def _init_worker(agent_spec: str, env_cfg: EnvConfig | str, agent_kw: dict) -> None:
    """Build the worker's env and agent; the config comes as the object (pickled: JSON would
    turn an infinite value into null) or as its JSON."""
    from sonarfollow.agents.registry import make_agent

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    cfg = env_cfg if isinstance(env_cfg, EnvConfig) else EnvConfig.model_validate_json(env_cfg)
    _WORKER["env"] = SonarFollowEnv(cfg)
    _WORKER["agent"] = make_agent(agent_spec, cfg, **agent_kw)
    check_fits(_WORKER["agent"], _WORKER["env"])


def _worker_episode(job: tuple[str, int]) -> Episode:
    if "error" in _WORKER:
        raise _WORKER["error"]
    return run_episode(_WORKER["agent"], _WORKER["env"], *job)


def run_suite(agent_spec: str, env_cfg: EnvConfig, seeds: int = DEFAULT_SEEDS, workers: int | None = None,
              agent_kw: dict | None = None, progress: bool = True, desc: str | None = None,
              robustness: bool = False, seed_base: int | None = None) -> list[Episode]:
    """Run every (scenario, seed) of the suite; results in suite order whatever the workers.
    ``robustness``: in seeded randomised worlds, on the robustness seeds. ``seed_base``: other
    seeds instead (``VALIDATION_SEED_BASE``: to choose between models or configs without the suite)."""
    if robustness:
        env_cfg = robust_config(env_cfg)
    if seed_base is None:
        seed_base = ROBUSTNESS_SEED_BASE if robustness else EVAL_SEED_BASE
    jobs = suite(env_cfg, seeds, seed_base)
    agent_kw = agent_kw or {}
    workers = min(os.cpu_count() or 1, len(jobs)) if workers is None else workers
    parallel = workers > 1 and len(jobs) >= 8
    # Bad input fails here, in the parent, before any worker starts. int8's agent quantises
    # (calibration rollouts, and with QAT a fine-tuning): done once here, its integer model
    # goes to the workers, which then only load it.
    try:
        _init_worker(agent_spec, env_cfg, agent_kw)
    except BaseException:
        _WORKER.clear()
        raise
    if parallel and agent_spec.startswith("int8") and "quant_model" not in agent_kw:
        agent_kw = {**agent_kw, "quant_model": _WORKER["agent"].q}
    if parallel:
        _WORKER.clear()  # the parent's copy was the check
    bar = tqdm(total=len(jobs), desc=desc or f"evaluate {agent_spec}", disable=not progress, leave=False)
    try:
        if not parallel:
            eps = []
            for job in jobs:
                eps.append(_worker_episode(job))
                bar.update()
        else:
            pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_pool_worker,
                                       initargs=(os.getpid(), agent_spec, env_cfg, agent_kw))
            try:
                eps = []
                for ep in pool.map(_worker_episode, jobs, chunksize=max(1, len(jobs) // (4 * workers))):
                    eps.append(ep)
                    bar.update()
            except BrokenProcessPool:  # not an exception of ours: the process itself went away
                raise RuntimeError("an evaluation worker process died (killed, out of memory, or a crash in "
                                   "native code such as the physics engine's abort); rerun with --workers 1 "
                                   "to see its own message") from None
            finally:  # on an error or Ctrl-C: no waiting for the episodes still queued
                pool.shutdown(wait=True, cancel_futures=True)
    finally:
        bar.close()
        _WORKER.clear()
    return eps


# -- reporting -----------------------------------------------------------------------------------
def _fmt1(metric: str, v: float) -> str:
    if math.isinf(v):
        return "∞"
    if math.isnan(v):
        return "–"
    if metric in RATES:
        return f"{100 * v:.1f}"
    if metric == "energy_j":
        return f"{v:.1f}"
    if metric.startswith("reacquire"):
        return f"{v:.2f}"
    return f"{v:.4f}" if metric == "dduty" else f"{v:.3f}"


def _fmt(metric: str, v: float, ci=None) -> str:
    """A metric with its 95 % interval when there is one: ``0.131 [0.118, 0.145]``."""
    unit = " %" if metric in RATES else ""
    text = _fmt1(metric, v) + unit
    if ci is not None:
        text += f" [{_fmt1(metric, ci[0])}, {_fmt1(metric, ci[1])}]"
    return text


def _cells(row: dict) -> str:
    return " | ".join(_fmt(m, row[m], row.get(f"{m}_ci")) for m in TABLE_METRICS)


def _head(first: str) -> list[str]:
    return [f"| {first} | " + " | ".join(HEADERS[m] for m in TABLE_METRICS) + " |",
            "|" + "---|" * (len(TABLE_METRICS) + 1)]


ROW_NAMES = {"overall": "**overall** (mean over scenarios)", "overall_trackable": "**overall, trackable only**",
             "pooled": "pooled (every episode)",
             "feasible": "pooled, robot could follow (leader's peak ≤ its top speed)",
             "infeasible": "pooled, leader outran the robot"}


def markdown_table(by_scenario: dict[str, dict[str, float]]) -> str:
    """Per-scenario table of one agent, then its overall rows; a scenario no agent can do
    (:data:`~sonarfollow.envs.scenarios.TRACKABLE`) marked †, with a footnote saying why."""
    from sonarfollow.envs.scenarios import REGISTRY, TRACKABLE

    lines = _head("scenario")
    flagged = [sc for sc in by_scenario if sc not in OVERALL and sc in REGISTRY and sc not in TRACKABLE]
    for sc, row in by_scenario.items():
        name = ROW_NAMES.get(sc, f"{sc} †" if sc in flagged else sc)
        lines.append(f"| {name} | {_cells(row)} |")
    for sc in flagged:
        lines.append(f"\n† {sc}: {REGISTRY[sc].purpose}")
    return "\n".join(lines)


def comparison_table(summaries: dict[str, dict[str, float]]) -> str:
    """Overall metrics of several agents side by side (one row each)."""
    lines = _head("agent")
    for name, row in summaries.items():
        lines.append(f"| {name} | {_cells(row)} |")
    return "\n".join(lines)


def multi_seed_table(per_seed: dict[str, dict[str, float]], label: str = "PPO") -> str:
    """One row per training seed, then their mean, min and max per metric."""
    lines = _head("seed")
    for seed, row in per_seed.items():
        lines.append(f"| {label} seed {seed} | " + " | ".join(_fmt(m, row[m]) for m in TABLE_METRICS) + " |")
    for name, fn in (("mean", np.mean), ("min", np.min), ("max", np.max)):
        vals = {m: float(fn([row[m] for row in per_seed.values()])) for m in TABLE_METRICS}
        lines.append(f"| **{name}** | " + " | ".join(_fmt(m, vals[m]) for m in TABLE_METRICS) + " |")
    return "\n".join(lines)


def firmware_stats(eps: list[Episode]) -> dict[str, int]:
    """The firmware in the loop's suite statistics (cycles, the deepest stack:
    ``firmware_agent.summarise_stats``); empty for an agent without any."""
    extra = [e.extra for e in eps if e.extra]
    if not extra:
        return {}
    from sonarfollow.agents.firmware_agent import summarise_stats

    return summarise_stats(extra)


def write_results(eps: list[Episode], out_dir: str | Path, label: str, env_cfg: EnvConfig) -> dict:
    from sonarfollow.evaluation import plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    by = summarise_by_scenario(eps)
    data = {"agent": label, "metrics": by,
            "episodes": [{k: v for k, v in e.__dict__.items() if k != "trace"} for e in eps]}
    fw = firmware_stats(eps)
    if fw:
        data["firmware"] = fw
    write_json(out / "metrics.json", data)
    (out / "metrics.md").write_text(f"# {label}\n\n{markdown_table(by)}\n")
    plots.gap_over_time(eps, env_cfg, out / "gap.png", title=label)
    plots.trajectories(eps, out / "trajectories.png", title=label)
    return by


def read_episodes(metrics_json: str | Path) -> list[Episode]:
    """The episodes of a ``metrics.json`` (:func:`write_results`), for paired comparisons."""
    from sonarfollow.common.jsonio import read_json

    fields = set(Episode.__dataclass_fields__)
    rows = read_json(metrics_json)["episodes"]
    if any("sq_err_all" not in e or "left_behind" not in e for e in rows):
        raise ValueError(f"{metrics_json} was written before evaluation v2 (no tracking error): evaluate again")
    return [Episode(**{k: v for k, v in e.items() if k in fields}) for e in rows]


def evaluate(agent_spec: str, env_config: str | None = None, seeds: int = DEFAULT_SEEDS, workers: int | None = None,
             out_dir: str | Path | None = None, label: str | None = None, agent_kw: dict | None = None,
             robustness: bool = False) -> dict:
    env_cfg = load_env_config(env_config)
    label = (label or agent_spec) + (" (robustness)" if robustness else "")
    out_dir = check_output_dir(out_dir or Path("results") / (label.replace(" (robustness)", "__robustness")
                                                             .replace("/", "_").replace(":", "_")))
    eps = run_suite(agent_spec, env_cfg, seeds, workers, agent_kw, robustness=robustness)
    env_cfg = robust_config(env_cfg) if robustness else env_cfg
    by = write_results(eps, out_dir, label, env_cfg)
    print(f"{label}: {len(eps)} episodes ({seeds} seeds × {len(env_cfg.episode.scenarios)} scenarios)")
    print(markdown_table(by))
    fw = firmware_stats(eps)
    if fw:
        print(f"firmware: {fw.get('infer_cycles')} cycles per inference (median), deepest stack "
              f"{fw.get('stack_b')} B over {fw['stack_episodes']} of {len(eps)} episodes")
    print(f"results in {out_dir}/ (metrics.json, metrics.md, gap.png, trajectories.png)")
    return by
