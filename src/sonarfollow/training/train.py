"""``sonarfollow train``: PPO (stable-baselines3) on SonarFollow-v0.

Thin by design: the algorithm is SB3's; this module is configuration, env construction, the
behaviour-cloning warm start from the S-path controller, callbacks (progress, periodic
evaluation on the suite's scenarios with validation seeds and best-model keeping, atomic
checkpoints) and the run folder ``runs/{env}__{config}__{seed}__{time}/``::

    config.yaml        the training config as run (plus the env config it resolved to)
    meta.json          status (running / finished / failed / interrupted: ``sonarfollow.common.runstate``),
                       commit, seed, timings, steps done, the kept model's step and score
    tb/                TensorBoard logs
    checkpoints/       latest.zip + state.json, written atomically every interval
    candidates/        the periodic evaluation's best few (``eval.finalists``), re-run at the end
    best_model.zip     the kept model: the finalist best on fresh validation seeds (or the best
                       of the periodic evaluation alone when ``eval.finalists`` is 1)
    final_model.zip
    report.md          full suite: the policy next to the S-path controller
"""

from __future__ import annotations

import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Literal, Optional, get_args

import numpy as np
import yaml
from pydantic import ConfigDict, Field, StrictInt, field_validator, model_validator
from tqdm import tqdm

from sonarfollow.common.children import EnvInChild
from sonarfollow.common.paths import PACKAGE_DIR
from sonarfollow.export.actor import MAX_HIDDEN_LAYERS, MAX_WIDTH, actor_from_sb3_policy, load_model
from sonarfollow.evaluation.evaluate import (FINALIST_SEED_BASE, comparison_table, markdown_table, run_suite, summarise,
                                             write_results)
from sonarfollow.evaluation.score import run_suite_with, score, score_worlds
from sonarfollow.envs import ENV_ID
from sonarfollow.common import runstate
from sonarfollow.common.jsonio import read_json, write_json
from sonarfollow.common.config import CONFIG_DIR, StrictModel, config_path, deep_merge, migrate, read_yaml, strip_version, validate
from sonarfollow.envs.config import EnvConfig, dump_env_config, env_config_from_saved, load_env_config

DEFAULT_TRAIN_CONFIG = CONFIG_DIR / "train" / "ppo.yaml"


MAX_STEPS = 1_000_000_000
"""The bound on every step count of a training config (a billion steps: days on this machine)."""


def _scalar_kinds(annotation) -> set:
    """The scalar types (bool, int, float) a field's annotation takes, ``Optional`` unwrapped."""
    return {a for a in (get_args(annotation) or (annotation,)) if a in (bool, int, float)}


class _TrainModel(StrictModel):
    """A section of the training config, as strict as the env config's and stricter: no NaN or
    infinity in any float, and no coercion at all — ``n_epochs: "4"``, ``n_envs: 2.0``,
    ``seed: true`` or ``enabled: "yes"`` are refused with the key named, not read as 4, 2,
    1 or True (an int is taken where a float is due: ``gamma: 1``). Lists are taken for tuples
    (YAML has no tuples, and a saved config dumps them as lists), their elements as strict as
    the rest. The shared :class:`~sonarfollow.common.config.StrictModel` (the env config's) is unchanged."""

    model_config = ConfigDict(strict=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_coercion(cls, v, info):
        """Pydantic's strict mode refuses these too; this says what was given and what to write."""
        kinds = _scalar_kinds(cls.model_fields[info.field_name].annotation)
        if not kinds or v is None:
            return v
        if isinstance(v, str) and kinds & {int, float}:
            try:
                float(v)
            except ValueError:
                return v  # not a number at all: pydantic's own message
            hint = ("YAML 1.1 reads 3e-5 as text: write 3.0e-5" if "e" in v.lower() and "." not in v
                    else "write it unquoted")
            raise ValueError(f"a number, not the text {v!r} ({hint})")
        if bool in kinds:
            if not isinstance(v, bool):
                raise ValueError(f"true or false, not {v!r}")
        elif isinstance(v, bool):
            raise ValueError(f"{'a number' if float in kinds else 'a whole number'}, not the boolean {str(v).lower()}")
        elif float not in kinds and isinstance(v, float):
            hint = f" (write {int(v)})" if v.is_integer() else ""
            raise ValueError(f"a whole number, not {v!r}{hint}")
        return v


def _widths() -> Any:
    return Field(strict=False)  # a YAML list for the tuple; the widths themselves strict ints


class PolicyConfig(_TrainModel):
    actor: tuple[StrictInt, ...] = _widths()
    critic: tuple[StrictInt, ...] = _widths()
    log_std_init: float = Field(ge=-5.0, le=1.0)
    """The actor's initial log standard deviation (the actions are duties in [-1, 1]: a standard
    deviation from 0.007 to 2.7)."""
    asymmetric: bool = False
    """The critic also sees privileged simulator state (``agents/asymmetric.py``); the actor,
    the only part exported, sees just the robot's inputs."""

    @model_validator(mode="after")
    def _exportable(self) -> "PolicyConfig":
        if len(self.actor) > MAX_HIDDEN_LAYERS or any(not 1 <= w <= MAX_WIDTH for w in self.actor):
            raise ValueError(f"actor {list(self.actor)}: the int8 export takes at most {MAX_HIDDEN_LAYERS} "
                             f"hidden layers of 1..{MAX_WIDTH} units")
        if not self.critic or len(self.critic) > 8 or any(not 1 <= w <= 4096 for w in self.critic):
            raise ValueError(f"critic {list(self.critic)}: needs 1..8 hidden layers of 1..4096 units")
        return self


class PPOParams(_TrainModel):
    learning_rate: float = Field(gt=0, le=1)
    learning_rate_final: Optional[float] = Field(default=None, gt=0, le=1)
    """Anneal the learning rate linearly from ``learning_rate`` at the first step to this at
    ``total_timesteps`` (SB3's ``LinearSchedule``; a resumed run continues on the same line).
    None: constant."""
    n_steps: int = Field(ge=8, le=1_000_000)
    batch_size: int = Field(ge=8, le=1_000_000)
    """At most ``n_steps · n_envs`` (one rollout)."""
    n_epochs: int = Field(ge=1, le=100)
    gamma: float = Field(gt=0, le=1)
    gae_lambda: float = Field(gt=0, le=1)
    clip_range: float = Field(gt=0, le=1)
    ent_coef: float = Field(ge=0, le=1)
    vf_coef: float = Field(ge=0, le=10)
    max_grad_norm: float = Field(gt=0, le=100)
    target_kl: Optional[float] = Field(default=None, gt=0, le=1)
    """Stop an update's epochs early once the approximate KL to the old policy passes this."""


class BCConfig(_TrainModel):
    enabled: bool
    episodes: int = Field(ge=1, le=100)  # the bounds keep every round's and seed's rollouts apart (BC_SEED_BASE)
    epochs: int = Field(ge=1, le=10_000)
    learning_rate: float = Field(gt=0, le=1)
    dagger_iterations: int = Field(ge=0, le=9)
    """Rounds of DAgger: the student drives, the S-path controller (fed the same observations)
    labels, the data grows and the student is refit — against compounding errors."""
    critic_warmup_steps: int = Field(ge=0, le=MAX_STEPS)
    """PPO steps with the cloned actor frozen, so the critic learns its values first."""


class EvalConfig(_TrainModel):
    interval_steps: int = Field(ge=1, le=MAX_STEPS)
    seeds: int = Field(ge=1, le=50)
    final_seeds: int = Field(ge=1, le=1000)
    finalists: int = Field(default=1, ge=1, le=32)
    """The periodic evaluation's best this many models are kept and, at the end, run again on
    ``finalist_seeds`` fresh validation seeds per scenario in the nominal world and randomised;
    the best of them by the mean :func:`score` of the two is the kept model (1: the periodic
    evaluation's best, its pick biased upwards by the noise of its few episodes)."""
    finalist_seeds: int = Field(default=20, ge=1, le=50)


class TrainConfig(_TrainModel):
    seed: int = Field(ge=0, lt=400)  # keeps every training seed (envs, behaviour cloning) < 900,000
    total_timesteps: int = Field(ge=1, le=MAX_STEPS)
    n_envs: int = Field(ge=1, le=64)
    vec_env: Literal["subproc", "batched"] = "batched"
    """How the n_envs are stepped: ``batched`` (``training/vec_env.py``: all in this process, no
    pipes; 1.3–1.6x faster for 8 envs on 2 cores) or ``subproc`` (SB3's SubprocVecEnv, one
    process per env). The same envs, seeds and trajectories: the same trained model bit for bit."""
    env_config: str | None = None
    env_overrides: dict = {}
    """A partial env config applied over ``env_config`` for training only (the robustness suite
    and validation keep theirs), e.g. ``randomization: {nominal_prob: 0.25}``."""
    nominal_ramp_steps: int = Field(default=0, ge=0, le=MAX_STEPS)
    """A curriculum over the randomisation (0: off): the share of training episodes run in the
    nominal world falls linearly from 1 at step 0 to the env's ``randomization.nominal_prob`` at
    this step, and stays there (:func:`nominal_share`); nothing over a world without randomisation."""
    policy: PolicyConfig
    ppo: PPOParams
    behaviour_cloning: BCConfig
    eval: EvalConfig
    checkpoint_interval_steps: int = Field(ge=1, le=MAX_STEPS)

    @model_validator(mode="after")
    def _one_rollout_holds_a_batch(self) -> "TrainConfig":
        if self.ppo.batch_size > self.ppo.n_steps * self.n_envs:
            raise ValueError(f"ppo.batch_size {self.ppo.batch_size} is more than one rollout holds "
                             f"(ppo.n_steps {self.ppo.n_steps} x n_envs {self.n_envs} = {self.ppo.n_steps * self.n_envs})")
        return self


TRAIN_SCHEMA_VERSION = 2
"""Version of the training config schema (1: before versions existed)."""


def _train_v1_to_v2(data: dict) -> dict:
    """v1 had no asymmetric critic and no KL target: spell out those defaults."""
    out = dict(data)
    out["policy"] = {"asymmetric": False, **out.get("policy", {})}
    out["ppo"] = {"target_kl": None, **out.get("ppo", {})}
    return out


TRAIN_MIGRATIONS = {1: _train_v1_to_v2}


def load_configs(config: str | Path | None = None, overrides: dict | None = None) -> tuple[TrainConfig, EnvConfig]:
    """The training config and the env config it trains in (its ``env_config`` and ``env_overrides``)."""
    cfg = load_train_config(config, overrides)
    return cfg, load_env_config(config_path(cfg.env_config) if cfg.env_config else None, cfg.env_overrides or None)


def ramps(cfg: TrainConfig, env_cfg: EnvConfig) -> bool:
    """Whether the training world's randomisation is phased in (a ramp, over a randomised world:
    over the nominal world there is nothing to phase in, as ``nominal_prob`` does nothing there)."""
    return cfg.nominal_ramp_steps > 0 and env_cfg.randomization.enabled


def nominal_share(cfg: TrainConfig, env_cfg: EnvConfig, step: int) -> float:
    """The share of nominal episodes at training step ``step``: 1 → ``nominal_prob`` linearly
    over ``nominal_ramp_steps``, then ``nominal_prob`` (without a ramp, always ``nominal_prob``)."""
    end = env_cfg.randomization.nominal_prob
    if not ramps(cfg, env_cfg) or step >= cfg.nominal_ramp_steps:
        return end
    return end + (1.0 - end) * (1.0 - step / cfg.nominal_ramp_steps)


def ppo_kwargs(p: PPOParams) -> dict:
    """SB3 ``PPO`` keyword arguments of the config (the schedule built from its two rates)."""
    kw = p.model_dump(exclude={"learning_rate_final"})
    if p.learning_rate_final is not None:
        from stable_baselines3.common.utils import LinearSchedule

        kw["learning_rate"] = LinearSchedule(p.learning_rate, p.learning_rate_final, 1.0)
    return kw


def load_train_config(path: str | Path | None = None, overrides: dict | None = None) -> TrainConfig:
    path = Path(path or DEFAULT_TRAIN_CONFIG)
    data = strip_version(read_yaml(DEFAULT_TRAIN_CONFIG), TRAIN_SCHEMA_VERSION, str(DEFAULT_TRAIN_CONFIG), "training")
    if path != DEFAULT_TRAIN_CONFIG:  # a partial YAML over the default, as env configs
        data = deep_merge(data, strip_version(read_yaml(path), TRAIN_SCHEMA_VERSION, str(path), "training"))
    if overrides:
        data = deep_merge(data, strip_version(overrides, TRAIN_SCHEMA_VERSION, "(overrides)", "training"))
    return validate(TrainConfig, data, str(path))


def train_config_from_saved(data: dict, source: str) -> TrainConfig:
    """A training config as saved in a run folder, migrated to today's schema (or refused)."""
    return validate(TrainConfig, migrate(data, TRAIN_SCHEMA_VERSION, TRAIN_MIGRATIONS, source, "training"), source)


def dump_train_config(cfg: TrainConfig) -> dict:
    return {"schema_version": TRAIN_SCHEMA_VERSION, **cfg.model_dump(mode="json")}


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=PACKAGE_DIR).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _atomic_save(model, path: Path) -> None:
    tmp = path.with_name(path.stem + ".tmp.zip")
    model.save(tmp)
    os.replace(tmp, path)


def _read_json(path: Path) -> dict:
    """A run folder's JSON file, or a ConfigError that names it."""
    from sonarfollow.envs.config import ConfigError

    try:
        data = read_json(path)
    except FileNotFoundError:
        raise ConfigError(f"{path} is missing") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path} is unreadable ({exc}): the run folder is damaged") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a JSON object: the run folder is damaged")
    return data


def clean_partial_writes(run_dir: Path) -> list[Path]:
    """Remove what a kill in the middle of an atomic save leaves (``*.tmp.zip``, ``*.tmp``)
    from a run folder and its checkpoints; the files they were to replace are intact."""
    gone = []
    for folder in (run_dir, run_dir / "checkpoints", run_dir / "candidates"):
        for p in [*folder.glob("*.tmp.zip"), *folder.glob("*.tmp")]:
            if p.is_file():
                p.unlink()
                gone.append(p)
    return gone


def new_run_dir(runs_dir: Path, name: str) -> Path:
    """Create ``runs_dir/name``, or ``name__2``, ``name__3``, … when it is taken (two runs
    started in the same second): never another run's folder."""
    runs_dir.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        path = runs_dir / (name if k == 1 else f"{name}__{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"{runs_dir}: 999 run folders named {name}[__k] exist already")


# -- behaviour cloning ------------------------------------------------------------------------------
BC_SEED_BASE = 500_000
"""Episode seeds of the behaviour-cloning rollouts: ``+ 1000·seed + 100·round + k``."""


def collect_labelled(env_cfg: EnvConfig, episodes: int, seed: int, student=None, round_: int = 0, labeller=None,
                     seed_base: int = BC_SEED_BASE):
    """Labelled observations: without ``student`` the labeller drives; with it the student drives
    while the labeller, fed the same observations (and, if it has ``observe``, the env's info),
    labels. The labeller is an agent (default: the S-path controller); episode ``k`` of round
    ``round_`` has seed ``seed_base + 1000·seed + 100·round_ + k``, the scenarios in turn."""
    from sonarfollow.agents.s_path import SPathAgent
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    env = SonarFollowEnv(env_cfg)
    teacher = SPathAgent.from_config(env_cfg) if labeller is None else labeller
    observe = getattr(teacher, "observe", None)
    names = env_cfg.episode.scenarios
    obs_l, act_l = [], []
    for k in range(episodes):
        obs, info = env.reset(seed=seed_base + 1000 * seed + 100 * round_ + k,
                              options={"scenario": names[k % len(names)]})
        teacher.reset()
        done = False
        while not done:
            if observe is not None:
                observe(info)
            label = teacher.act(obs)
            obs_l.append(obs)
            act_l.append(label)
            obs, _, term, trunc, info = env.step(label if student is None else student.act(obs))
            done = term or trunc
    return np.asarray(obs_l, np.float32), np.asarray(act_l, np.float32)


def behaviour_clone(model, obs: np.ndarray, act: np.ndarray, cfg: BCConfig, seed: int) -> float:
    import torch

    pol = model.policy
    params = list(pol.mlp_extractor.policy_net.parameters()) + list(pol.action_net.parameters())
    opt = torch.optim.Adam(params, lr=cfg.learning_rate)
    x, y = torch.as_tensor(obs), torch.as_tensor(act)
    gen = torch.Generator().manual_seed(seed)
    loss_v = math.nan
    for _ in range(cfg.epochs):
        perm = torch.randperm(len(x), generator=gen)
        for i in range(0, len(x), 256):
            idx = perm[i:i + 256]
            mean = pol.action_net(pol.mlp_extractor.forward_actor(x[idx]))
            loss = torch.mean((mean - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_v = float(loss.detach())
    return loss_v


# -- callbacks -------------------------------------------------------------------------------------
def _make_callback(run_dir: Path, cfg: TrainConfig, env_cfg: EnvConfig, state: dict, total: int, on_eval=None,
                   on_checkpoint: Callable[[int, float], None] | None = None,
                   train_seconds: Callable[[], float] | None = None):
    """``train_seconds()``: the run's PPO time so far, every part of it (saved with each
    checkpoint's state: what a resume from it starts from); ``on_checkpoint(step, seconds)``:
    called after each checkpoint is written (train updates the run's meta.json)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from sonarfollow.agents.ppo import PolicyAgent

    class TrainCallback(BaseCallback):
        def _actor_params(self):
            pol = self.model.policy
            return [*pol.mlp_extractor.policy_net.parameters(), *pol.action_net.parameters(), pol.log_std]

        def _freeze_actor(self, frozen: bool) -> None:
            for p in self._actor_params():
                p.requires_grad_(not frozen)

        def _on_training_start(self) -> None:
            self.warmup_until = state.setdefault("warmup_until", cfg.behaviour_cloning.critic_warmup_steps
                                                 if cfg.behaviour_cloning.enabled else 0)
            self._freeze_actor(self.num_timesteps < self.warmup_until)
            self.bar = tqdm(total=total, initial=self.num_timesteps, desc="train", unit="step", smoothing=0.05)
            self.next_eval = state.get("next_eval", cfg.eval.interval_steps)
            self.next_ckpt = state.get("next_ckpt", cfg.checkpoint_interval_steps)
            self.last = self.num_timesteps
            if self.num_timesteps == 0:
                self._evaluate()  # the warm-started actor is a candidate for best too

        def _on_rollout_start(self) -> None:
            if ramps(cfg, env_cfg):
                share = nominal_share(cfg, env_cfg, self.num_timesteps)
                self.training_env.env_method("set_nominal_prob", share)
                self.logger.record("train/nominal_share", share)

        def _on_step(self) -> bool:
            self.bar.update(self.num_timesteps - self.last)
            self.last = self.num_timesteps
            if self.num_timesteps >= self.warmup_until and not self._actor_params()[0].requires_grad:
                self._freeze_actor(False)
            if self.num_timesteps >= self.next_eval:
                self.next_eval += cfg.eval.interval_steps
                self._evaluate()
            if self.num_timesteps >= self.next_ckpt:
                self.next_ckpt += cfg.checkpoint_interval_steps
                self._checkpoint()
            return True

        def _evaluate(self) -> None:
            agent = PolicyAgent(actor_from_sb3_policy(self.model.policy))
            eps = run_suite_with(agent, env_cfg, cfg.eval.seeds)
            s = summarise(eps, bootstrap=0)
            sc = score(s)
            self.logger.record("eval/score", sc)
            self.logger.record("eval/in_beam_rms_m", s["in_beam_rms_m"])
            self.logger.record("eval/track_err_median_m", s["track_err_median_m"])
            self.logger.record("eval/left_behind_rate", s["left_behind_rate"])
            self.logger.record("eval/collision_rate", s["collision_rate"])
            self.logger.record("eval/lost_rate", s["lost_rate"])
            state.setdefault("curve", []).append([self.num_timesteps, sc, s["in_beam_rms_m"]])
            if cfg.eval.finalists > 1:  # a new best is always one
                _keep_candidate(self.model, run_dir, state, cfg.eval.finalists, self.num_timesteps, sc)
            if sc > state.get("best_score", -math.inf):
                state["best_score"] = sc
                state["best_step"] = self.num_timesteps
                if cfg.eval.finalists > 1:
                    _atomic_copy(_candidate(run_dir, self.num_timesteps), run_dir / "best_model.zip")
                else:
                    _atomic_save(self.model, run_dir / "best_model.zip")
            self.bar.set_postfix(score=f"{sc:.3f}", best=f"{state['best_score']:.3f}", track=f"{s['track_err_median_m']:.3f}")
            if on_eval is not None:  # may raise (a sweep's pruning): it propagates out of train()
                on_eval(self.num_timesteps, sc)

        def _checkpoint(self) -> None:
            ck = run_dir / "checkpoints"
            ck.mkdir(exist_ok=True)
            _atomic_save(self.model, ck / "latest.zip")
            state.update(num_timesteps=self.num_timesteps, next_eval=self.next_eval, next_ckpt=self.next_ckpt)
            if train_seconds is not None:
                state["train_seconds"] = train_seconds()
            write_json(ck / "state.json", state)
            _prune_candidates(run_dir, state)  # only now: a resume from this state finds its files
            if on_checkpoint is not None:
                on_checkpoint(self.num_timesteps, state.get("train_seconds", 0.0))

        def _on_training_end(self) -> None:
            self.bar.close()

    return TrainCallback()


def _abort_workers(venv) -> None:
    """After Ctrl-C: kill the SubprocVecEnv workers instead of asking them to close — the
    interrupt may have cut a pipe message in half, and a polite close would wait on it forever."""
    for proc in getattr(venv, "processes", []):
        proc.kill()
        proc.join()
    if hasattr(venv, "processes"):
        for remote in venv.remotes:
            remote.close()
        venv.closed = True  # close() then does nothing more


# -- the kept model --------------------------------------------------------------------------------
def _candidate(run_dir: Path, step: int) -> Path:
    return run_dir / "candidates" / f"step_{step}.zip"


def _atomic_copy(src: Path, dst: Path) -> None:
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def _keep_candidate(model, run_dir: Path, state: dict, k: int, step: int, sc: float) -> None:
    """Save the model as a candidate if its periodic score is among the ``k`` best so far (ties:
    the earlier stays). ``state["candidates"]``: [step, score], best first. The file of the one
    it displaces stays until a checkpoint has written the state that no longer lists it
    (:func:`_prune_candidates`)."""
    cands = state.setdefault("candidates", [])
    if len(cands) >= k and sc <= cands[-1][1]:
        return
    _candidate(run_dir, step).parent.mkdir(exist_ok=True)
    _atomic_save(model, _candidate(run_dir, step))
    cands.append([step, sc])
    cands.sort(key=lambda c: -c[1])
    del cands[k:]


def _prune_candidates(run_dir: Path, state: dict) -> None:
    """Delete the candidate files ``state`` does not list (displaced ones, and those a killed run
    saved after the checkpoint its resume started from)."""
    kept = {_candidate(run_dir, step) for step, _ in state.get("candidates", [])}
    for p in (run_dir / "candidates").glob("*.zip"):
        if p not in kept:
            p.unlink()


def choose_finalist(run_dir: Path, cfg: TrainConfig, env_cfg: EnvConfig, state: dict,
                    workers: int | None = None) -> dict | None:
    """Run the kept candidates again on ``eval.finalist_seeds`` fresh validation seeds per
    scenario (``FINALIST_SEED_BASE``: apart from the periodic evaluation's and ``compare``'s)
    through :func:`score_worlds`, and make the best by the mean of the two worlds' scores the
    run's ``best_model.zip``. A periodic best is the maximum of ~20 noisy scores; a fresh score
    is not biased by that. Returns what ``meta.json`` records (None when ``eval.finalists`` is 1)."""
    _prune_candidates(run_dir, state)
    cands = []
    for step, periodic in state.get("candidates", []):
        if _candidate(run_dir, step).is_file():
            cands.append((step, periodic))
        else:
            print(f"warning: finalist {_candidate(run_dir, step)} is missing; left out", file=sys.stderr)
    if cfg.eval.finalists < 2 or not cands:
        return None
    rows = []
    for step, periodic in cands:
        worlds = score_worlds(str(_candidate(run_dir, step)), env_cfg, cfg.eval.finalist_seeds, FINALIST_SEED_BASE,
                              workers, desc=f"finalist step {step}")
        rows.append({"step": step, "periodic_score": periodic, "nominal": worlds["nominal"]["score"],
                     "randomised": worlds["randomised"]["score"], "score": worlds["both"]["score"]})
    best = max(rows, key=lambda r: r["score"])  # ties: the better periodic score (listed first)
    _atomic_copy(_candidate(run_dir, best["step"]), run_dir / "best_model.zip")
    print(f"finalists ({cfg.eval.finalist_seeds} validation seeds x {len(env_cfg.episode.scenarios)} scenarios, "
          f"nominal and randomised): " + ", ".join(f"step {r['step']} {r['score']:.3f}" for r in rows)
          + f"; kept step {best['step']}")
    return {"seeds": cfg.eval.finalist_seeds, "chosen_step": best["step"], "score": best["score"], "candidates": rows}


# -- the command -----------------------------------------------------------------------------------
def train(config: str | Path | None = None, resume: str | Path | None = None, runs_dir: str | Path = "runs",
          overrides: dict | None = None, final_eval: bool = True, workers: int | None = None,
          on_eval: Callable[[int, float], None] | None = None,
          configs: tuple[TrainConfig, EnvConfig] | None = None) -> Path:
    """``on_eval(step, score)`` is called after each periodic evaluation (its best model saved).
    ``configs``: the training and env configs already loaded (``config`` then only names the
    run), so that files edited while a multi-seed job runs do not reach its later seeds.

    The run's ``meta.json`` says what it is (:mod:`sonarfollow.common.runstate`): ``running`` from the
    start (or a resume) with this process's pid and host, updated at every checkpoint with the
    steps and ``train_seconds`` so far; ``finished`` once its models and meta are complete
    (before the report); ``failed`` (with the error) or ``interrupted`` (Ctrl-C) when training
    raises. ``train_seconds`` is the PPO time of every part up to the model's step: a resume
    starts from the last checkpoint's."""
    t_start = time.time()
    state: dict = {}
    if resume is not None:
        run_dir = Path(resume)
        if not (run_dir / "config.yaml").is_file():
            raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
        saved = yaml.safe_load((run_dir / "config.yaml").read_text())
        cfg = train_config_from_saved(saved["train"], str(run_dir / "config.yaml") + " (train)")
        env_cfg = env_config_from_saved(saved["env"], str(run_dir / "config.yaml") + " (env)")
        run_state = runstate.read_state(run_dir)
        if run_state.alive:
            raise runstate.RunStateError(f"{run_dir} is being trained (status: {run_state.describe()}): "
                                         "not resuming a run under way")
        if not (run_dir / "checkpoints" / "latest.zip").is_file():
            how = run_state.status + (f", {run_state.detail}" if run_state.detail else "")
            raise runstate.RunStateError(f"{run_dir} never reached a checkpoint (status: {how}): nothing to resume "
                                         "from; train it afresh")
        for p in clean_partial_writes(run_dir):
            print(f"removed {p}, left by an interrupted save", file=sys.stderr)
        # killed between writing the model and its state: the model knows its step count
        state_path = run_dir / "checkpoints" / "state.json"
        state = _read_json(state_path) if state_path.is_file() else {}
        meta = _read_json(run_dir / "meta.json")
        if run_state.status == runstate.RUNNING:  # on another host: cannot tell
            print(f"warning: {run_dir} says {run_state.describe()}; resuming it here", file=sys.stderr)
        runstate.set_status(run_dir, meta, runstate.RUNNING, resumed=datetime.now().strftime("%Y%m%d-%H%M%S"),
                            resumes=state.get("resumes", 0) + 1)
    else:
        cfg, env_cfg = configs or load_configs(config, overrides)  # validated before anything is built
        stem = Path(config or DEFAULT_TRAIN_CONFIG).stem
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        run_dir = new_run_dir(Path(runs_dir), f"{ENV_ID}__{stem}__{cfg.seed}__{stamp}")
        (run_dir / "config.yaml").write_text(yaml.safe_dump(
            {"train": dump_train_config(cfg), "env": dump_env_config(env_cfg)}, sort_keys=False))
        meta = {"commit": _git_commit(), "seed": cfg.seed, "started": stamp, "train_seconds": 0.0}
        runstate.set_status(run_dir, meta, runstate.RUNNING)
    try:
        model = _train_run(run_dir, cfg, env_cfg, state, meta, resume is not None, on_eval)
        finalists = choose_finalist(run_dir, cfg, env_cfg, state, workers)
        meta.update(steps=model.num_timesteps, curve=state.get("curve", []),
                    wall_seconds_last_session=time.time() - t_start, selection="periodic",
                    periodic_best_score=state.get("best_score"),
                    best_score=state.get("best_score"), best_step=state.get("best_step"))
        if finalists is not None:  # the fresh score: the better one to compare seeds by
            meta.update(selection="finalists", finalists=finalists, best_step=finalists["chosen_step"],
                        best_score=finalists["score"])
        runstate.set_status(run_dir, meta, runstate.FINISHED)
    except KeyboardInterrupt:
        _stopped(run_dir, meta, runstate.INTERRUPTED)
        raise
    except BaseException as exc:  # noqa: BLE001 — recorded, then raised as it was
        _stopped(run_dir, meta, runstate.FAILED, error=runstate.error_line(exc))
        raise
    if final_eval:
        report(run_dir, env_cfg, cfg.eval.final_seeds, workers)
    return run_dir


def _stopped(run_dir: Path, meta: dict, status: str, **fields) -> None:
    """Record how the run stopped; a failure to write it must not hide the error that stopped it."""
    try:
        runstate.set_status(run_dir, meta, status, **fields)
    except Exception as exc:  # noqa: BLE001
        print(f"warning: could not record status {status} in {run_dir / 'meta.json'}: {exc}", file=sys.stderr)


def _make_training_envs(cfg: TrainConfig, env_cfg: EnvConfig):
    """The vectorised envs PPO trains on: the batched env, or SB3's (subprocesses that die with us)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    if cfg.vec_env == "batched":
        from sonarfollow.training.vec_env import make_batched

        return make_batched(cfg.n_envs, config=env_cfg, privileged=cfg.policy.asymmetric)
    vec_cls = SubprocVecEnv if cfg.n_envs > 1 else DummyVecEnv
    vec_kw = {"start_method": "fork"} if vec_cls is SubprocVecEnv else {}
    wrapper = None
    if cfg.policy.asymmetric:
        from sonarfollow.agents.asymmetric import PrivilegedObservation

        wrapper = PrivilegedObservation
    env_fn = EnvInChild(SonarFollowEnv) if vec_cls is SubprocVecEnv else SonarFollowEnv
    return make_vec_env(env_fn, n_envs=cfg.n_envs, env_kwargs={"config": env_cfg}, vec_env_cls=vec_cls,
                        vec_env_kwargs=vec_kw, wrapper_class=wrapper)


def _new_model(run_dir: Path, cfg: TrainConfig, env_cfg: EnvConfig, venv, meta: dict):
    """A fresh PPO model on ``venv``, behaviour-cloned from the S-path controller (with DAgger
    rounds) when the config asks."""
    import torch
    from stable_baselines3 import PPO

    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    policy_kwargs = {"net_arch": {"pi": list(cfg.policy.actor), "vf": list(cfg.policy.critic)},
                     "activation_fn": torch.nn.ReLU, "log_std_init": cfg.policy.log_std_init}
    policy = "MlpPolicy"
    if cfg.policy.asymmetric:
        from sonarfollow.agents.asymmetric import AsymmetricActorCriticPolicy

        policy = AsymmetricActorCriticPolicy
        policy_kwargs["n_actor_inputs"] = SonarFollowEnv(env_cfg).observation_space.shape[0]
    model = PPO(policy, venv, seed=cfg.seed, device="cpu", verbose=0, tensorboard_log=str(run_dir / "tb"),
                policy_kwargs=policy_kwargs, **ppo_kwargs(cfg.ppo))
    if cfg.behaviour_cloning.enabled:
        bc = cfg.behaviour_cloning
        obs, act = collect_labelled(env_cfg, bc.episodes, cfg.seed)
        loss = behaviour_clone(model, obs, act, bc, cfg.seed)
        for r in range(1, bc.dagger_iterations + 1):
            student = actor_from_sb3_policy(model.policy)
            o2, a2 = collect_labelled(env_cfg, bc.episodes, cfg.seed, student=student, round_=r)
            obs, act = np.concatenate([obs, o2]), np.concatenate([act, a2])
            loss = behaviour_clone(model, obs, act, bc, cfg.seed + r)
        meta["bc"] = {"samples": len(obs), "final_mse": loss if math.isfinite(loss) else None,
                      "dagger_iterations": bc.dagger_iterations}
        print(f"behaviour cloning: {len(obs)} S-path-labelled samples "
              f"({bc.dagger_iterations} DAgger rounds), final MSE {loss:.4f}")
    return model


def _train_run(run_dir: Path, cfg: TrainConfig, env_cfg: EnvConfig, state: dict, meta: dict, resuming: bool,
               on_eval=None):
    """Build (or load) the model and its envs and run PPO to ``total_timesteps``; the final and,
    when no evaluation kept one, the best model saved. Returns the model."""
    import torch

    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    venv = _make_training_envs(cfg, env_cfg)
    cb = None
    try:
        if resuming:
            model = load_model(run_dir / "checkpoints" / "latest.zip", env=venv,  # nothing unpickled
                               tensorboard_log=str(run_dir / "tb"))
            state["resumes"] = state.get("resumes", 0) + 1
        else:
            model = _new_model(run_dir, cfg, env_cfg, venv, meta)
        # The envs' episode seeds: the run's own block, another one per resume (a resumed run does
        # not replay its opening episodes). After the model is built or loaded, since SB3 then
        # seeds the envs with the algorithm's seed (BaseAlgorithm.set_random_seed).
        venv.seed(cfg.seed * 1000 + state.get("resumes", 0) * 100)
        if ramps(cfg, env_cfg):  # before learn() resets the envs: their first episodes are drawn with it
            venv.env_method("set_nominal_prob", nominal_share(cfg, env_cfg, model.num_timesteps))
        remaining = cfg.total_timesteps - model.num_timesteps
        # the PPO time of every part up to the model's step: a resume adds its own to what the
        # checkpoint it starts from recorded (a killed part's time up to that checkpoint counts,
        # its time after it does not: the steps it made then are made again)
        before = _resumed_train_seconds(state, meta) if resuming else 0.0
        t0 = time.time()

        def train_seconds() -> float:
            return before + (time.time() - t0)

        def checkpointed(step: int, seconds: float) -> None:
            runstate.set_status(run_dir, meta, runstate.RUNNING, steps=step, checkpoint_step=step,
                                train_seconds=seconds)

        cb = _make_callback(run_dir, cfg, env_cfg, state, cfg.total_timesteps, on_eval, on_checkpoint=checkpointed,
                            train_seconds=train_seconds)
        if remaining > 0:
            model.learn(remaining, callback=cb, reset_num_timesteps=False, tb_log_name="ppo")
        meta["train_seconds"] = train_seconds()
        _atomic_save(model, run_dir / "final_model.zip")
        if not (run_dir / "best_model.zip").exists():
            _atomic_save(model, run_dir / "best_model.zip")
    except KeyboardInterrupt:  # the CLI prints this one line
        _abort_workers(venv)
        if (run_dir / "checkpoints" / "latest.zip").is_file():
            raise KeyboardInterrupt(f"continue with: sonarfollow train --resume {shlex.quote(str(run_dir))}") from None
        raise KeyboardInterrupt(f"before the first checkpoint of {run_dir}: nothing to resume") from None
    finally:
        if cb is not None and hasattr(cb, "bar"):
            cb.bar.close()  # SB3 calls _on_training_end only when learn() returns
        venv.close()
    return model


def _resumed_train_seconds(state: dict, meta: dict) -> float:
    """The PPO time up to the checkpoint a resume starts from: as its ``state.json`` records it
    (meta.json's when the state predates the record: a run of an older sonarfollow)."""
    for v in (state.get("train_seconds"), meta.get("train_seconds")):
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0:
            return float(v)
    return 0.0


def report(run_dir: Path, env_cfg: EnvConfig, seeds: int, workers: int | None = None) -> dict:
    """Full suite: the run's best policy next to the S-path controller, in evaluate's format,
    in the nominal world (the training env's randomisation off, as ``sonarfollow evaluate``)."""
    from sonarfollow.envs.robustness import nominal_config

    env_cfg = nominal_config(env_cfg)
    best = str(run_dir / "best_model.zip")
    policy_eps = run_suite(best, env_cfg, seeds, workers, desc="evaluate policy")
    base_eps = run_suite("s-path", env_cfg, seeds, workers, desc="evaluate s-path")
    by_pol = write_results(policy_eps, run_dir / "eval" / "ppo", "ppo", env_cfg)
    by_base = write_results(base_eps, run_dir / "eval" / "s-path", "s-path", env_cfg)
    meta = read_json(run_dir / "meta.json")
    table = comparison_table({"s-path": by_base["overall"], "ppo": by_pol["overall"]})
    text = (f"# Training report: {run_dir.name}\n\n"
            f"commit `{meta['commit']}`, seed {meta['seed']}, {meta['steps']} steps, "
            f"training {meta['train_seconds']:.0f} s\n\n## Full suite ({seeds} seeds x "
            f"{len(env_cfg.episode.scenarios)} scenarios)\n\n{table}\n\n## PPO per scenario\n\n"
            f"{markdown_table(by_pol)}\n\n## S-path per scenario\n\n{markdown_table(by_base)}\n")
    (run_dir / "report.md").write_text(text)
    print(table)
    print(f"report: {run_dir / 'report.md'}")
    meta["final"] = {"ppo": by_pol["overall"], "s-path": by_base["overall"]}
    write_json(run_dir / "meta.json", meta)
    return meta["final"]


def train_seeds(config: str | Path | None, seeds: list[int], runs_dir: str | Path = "runs",
                overrides: dict | None = None, workers: int | None = None) -> list[Path]:
    """Train one run per seed (each with its full-suite report), then table them: one row per
    seed and the mean, min and max of every metric — a claim about training holds for fresh runs."""
    from sonarfollow.evaluation.evaluate import multi_seed_table

    stem = Path(config or DEFAULT_TRAIN_CONFIG).stem
    # every config read and validated once, before the first run starts: edits of the files while
    # the job runs do not reach its later seeds
    configs = [load_configs(config, deep_merge(overrides or {}, {"seed": seed})) for seed in seeds]
    runs = [train(config, runs_dir=runs_dir, workers=workers, configs=c) for c in configs]
    finals = {str(seed): read_json(r / "meta.json")["final"] for seed, r in zip(seeds, runs)}
    text = ("## PPO on the full suite, every seed\n\n" + multi_seed_table({k: v["ppo"] for k, v in finals.items()})
            + "\n\n## S-path on the same episodes\n\n"
            + comparison_table({"s-path": next(iter(finals.values()))["s-path"]}) + "\n")
    out = _write_new(Path(runs_dir), f"seeds__{stem}__{'-'.join(map(str, seeds))}__{run_suffix(runs[0], stem, seeds[0])}",
                     text + "\nruns:\n" + "".join(f"* {r}\n" for r in runs))
    print(text)
    print(f"multi-seed table: {out}")
    return runs


def run_suffix(run_dir: Path, stem: str, seed: int) -> str:
    """What makes a run folder's name unique: its time stamp and ``__k`` (``20250101-073915__2``)."""
    prefix = f"{ENV_ID}__{stem}__{seed}__"
    return run_dir.name[len(prefix):] if run_dir.name.startswith(prefix) else run_dir.name


def _write_new(folder: Path, stem: str, text: str, ext: str = ".md") -> Path:
    """Write ``folder/stem.md`` (or ``stem__2.md``, ...) only as a new file, never over another
    job's, even one started in the same second: a hard link of a complete temporary file (it
    fails on an existing name, and the file appears whole or not at all), or where the
    filesystem has no hard links an exclusive create (``open(..., "x")``)."""
    import uuid

    folder.mkdir(parents=True, exist_ok=True)
    names = (folder / (f"{stem}{ext}" if k == 1 else f"{stem}__{k}{ext}") for k in range(1, 1000))
    tmp = folder / f".{stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    tmp.write_text(text)
    try:
        for path in names:
            try:
                os.link(tmp, path)
                return path
            except FileExistsError:
                continue
            except OSError:  # no hard links here (some network or FUSE filesystems)
                break
        else:
            raise FileExistsError(f"{folder}: 999 files named {stem}[__k]{ext} exist already")
    finally:
        tmp.unlink(missing_ok=True)
    for path in [path, *names]:  # from the name the link failed on
        try:
            with open(path, "x") as fh:
                fh.write(text)
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"{folder}: 999 files named {stem}[__k]{ext} exist already")
