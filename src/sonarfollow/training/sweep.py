"""``sonarfollow sweep``: a search over training and env config keys, on Optuna.

A sweep file (``configs/sweep/*.yaml``, validated like every config) names the search space
over any key of the training config (``ppo.learning_rate``) or of the env config
(``env.reward.search``), the objective, the budget per trial and the number of trials. Each
trial is an ordinary ``sonarfollow train`` run (its run folder named after the trial) with
the trial's values; its objective is a metric of its best model on the validation episodes
(the scenarios of the suite on validation seeds) with the penalties of model selection
(``train.penalties``); the default metric ``score`` makes the objective exactly that score.

The study lives in an Optuna storage: ``sqlite:///runs/sweeps.db`` by default, or any RDB URL
(``postgresql://user@host/db``, on psycopg2, the password from ``PGPASSWORD`` or ``~/.pgpass``)
given by ``--storage`` or ``$SONARFOLLOW_SWEEP_STORAGE``, so that workers on several machines
running the same command share its trials; no URL is printed with its password. Trials send a
heartbeat; a worker that dies leaves a trial whose heartbeat stops, which the next worker to
look marks failed and re-queues with the same values (Optuna's heartbeat and
``RetryHeartbeatStaleTrialCallback``). Every worker stays until the study has its number of
finished trials, so a re-queued trial always finds one; a rerun of the command continues the
study. Trials are pruned from the periodic validation evaluation of training (Optuna's pruners
on the model-selection score).

The sweep folder ``runs/sweep__<study>/`` holds each trial's config (``trials/``), its run
folder, ``results.md`` / ``results.csv`` and the plots ``optimization_history.png`` and
``param_importances.png``; ``--best PATH`` writes the best trial's config as a training YAML.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import json
import math
import os
import re
import socket
import time
import typing
import warnings
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, Field, field_validator, model_validator

from sonarfollow.evaluation.score import penalties, rms_or_worst, score
from sonarfollow.training.train import DEFAULT_TRAIN_CONFIG, TRAIN_SCHEMA_VERSION, TrainConfig
from sonarfollow.envs import ENV_ID
from sonarfollow.common.config import ConfigError, StrictModel, config_path, deep_merge, read_yaml, strip_version, validate
from sonarfollow.envs.config import ENV_SCHEMA_VERSION, EnvConfig
from sonarfollow.common.jsonio import read_json, write_json

METRIC_SIGN = {"score": 1.0, "track_err_median_m": -1.0, "in_beam_rms_m": -1.0, "in_band": 1.0, "dduty": -1.0,
               "energy_j": -1.0}
"""Objective metrics of the validation episodes and their sense (the objective is maximised)."""
RESERVED = {"total_timesteps": "budget_steps", "env_config": "env_config"}
"""Training keys the sweep file sets itself (and the sweep file's key that does)."""
STUDY_ATTR = "sonarfollow_sweep"
ENV_PREFIX = "env."
Scalar = bool | int | float | str | None


# -- the sweep file -------------------------------------------------------------------------------
class Param(StrictModel):
    """One searched key: ``choices``, or a range ``low``..``high`` (integers if both are)."""

    low: int | float | None = None
    high: int | float | None = None
    log: bool = False
    step: int | float | None = None
    choices: tuple[Scalar, ...] | None = None

    @model_validator(mode="after")
    def _shape(self) -> "Param":
        if self.choices is not None:
            if self.low is not None or self.high is not None or self.step is not None or self.log:
                raise ValueError("give either choices or low/high (with log or step), not both")
            if not self.choices or len(set(map(repr, self.choices))) != len(self.choices):
                raise ValueError("choices must be a non-empty list of distinct values")
            return self
        if self.low is None or self.high is None:
            raise ValueError("a range needs both low and high (or give choices)")
        if isinstance(self.low, bool) or isinstance(self.high, bool):
            raise ValueError("low/high must be numbers")
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low >= self.high:
            raise ValueError(f"low ({self.low}) must be below high ({self.high})")
        if self.log and self.low <= 0:
            raise ValueError("a log range needs low > 0")
        if self.log and self.step is not None:
            raise ValueError("a log range takes no step")
        if self.step is not None and self.step <= 0:
            raise ValueError("step must be positive")
        if self.kind == "int" and self.step is not None and not isinstance(self.step, int):
            raise ValueError("an integer range takes an integer step")
        return self

    @property
    def kind(self) -> str:
        if self.choices is not None:
            return "categorical"
        return "int" if isinstance(self.low, int) and isinstance(self.high, int) else "float"

    def probes(self) -> list:
        """Values validated against the config before any trial runs."""
        if self.choices is not None:
            return list(self.choices)
        return [self.low, self.high]

    def suggest(self, trial, name: str):
        if self.kind == "categorical":
            return trial.suggest_categorical(name, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(name, self.low, self.high, step=self.step or 1, log=self.log)
        return trial.suggest_float(name, float(self.low), float(self.high), step=self.step, log=self.log)


class ObjectiveConfig(StrictModel):
    metric: Literal[tuple(METRIC_SIGN)] = "score"  # type: ignore[valid-type]
    """The metric of the validation episodes: ``score`` (``evaluation.score.score``, model selection's own) or
    one metric, with collisions and target loss costing as in ``train.penalties``."""
    seeds: int | None = Field(default=None, ge=1, le=1000)
    """Validation seeds per scenario (null: the training config's ``eval.seeds``, the episodes
    the best model was picked on)."""


class SamplerConfig(StrictModel):
    kind: Literal["tpe", "random"] = "tpe"
    startup_trials: int = Field(default=10, ge=0)
    """Random trials before TPE models the space."""


class PrunerConfig(StrictModel):
    kind: Literal["none", "median", "threshold"] = "median"
    startup_trials: int = Field(default=4, ge=0)
    """median: trials finished before any is pruned."""
    warmup_steps: int = Field(default=0, ge=0)
    """No pruning at evaluations before this training step."""
    lower: float | None = None
    """threshold: prune a trial whose evaluation score falls below this."""

    @model_validator(mode="after")
    def _lower(self) -> "PrunerConfig":
        if (self.kind == "threshold") != (self.lower is not None):
            raise ValueError("lower is required by kind threshold and taken by no other pruner")
        return self


class WorkerConfig(StrictModel):
    heartbeat_s: int = Field(default=10, ge=1)
    """A running trial's heartbeat period."""
    grace_s: int = Field(default=60, ge=1)
    """A trial whose heartbeat is older than this is taken as dead: failed and re-queued."""
    max_retries: int = Field(default=2, ge=0)

    @model_validator(mode="after")
    def _grace(self) -> "WorkerConfig":
        if self.grace_s <= self.heartbeat_s:
            raise ValueError("grace_s must exceed heartbeat_s")
        return self


class SweepConfig(StrictModel):
    study: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_.-]+$")
    """Study name (default: the sweep file's stem); also names the sweep folder."""
    trials: int = Field(ge=1)
    """Finished (complete or pruned) trials the study wants."""
    seed: int = Field(default=0, ge=0)
    train_config: str | None = None
    """The training YAML the trials start from (default configs/train/ppo.yaml)."""
    env_config: str | None = None
    """The partial env YAML the trials start from (default: the training config's)."""
    budget_steps: int = Field(ge=1)
    """total_timesteps of each trial."""
    overrides: dict[str, Any] = {}
    """Training-config keys fixed for every trial (a partial training config)."""
    objective: ObjectiveConfig = ObjectiveConfig()
    sampler: SamplerConfig = SamplerConfig()
    pruner: PrunerConfig = PrunerConfig()
    workers: WorkerConfig = WorkerConfig()
    final_report: bool = True
    """Each trial's full-suite report (held-out seeds, next to the S-path controller)."""
    space: dict[str, Param] = Field(min_length=1)

    @field_validator("overrides")
    @classmethod
    def _no_reserved(cls, v: dict) -> dict:
        for k, by in RESERVED.items():
            if k in v:
                raise ValueError(f"{k} is set by the sweep file's {by}")
        return v


def _leaf(model: type[BaseModel], path: list[str], key: str):
    """The annotation a dotted key names in a config model (unknown keys refused)."""
    cur: Any = model
    for i, part in enumerate(path):
        if isinstance(cur, type) and issubclass(cur, BaseModel):
            fields = cur.model_fields
            if part not in fields:
                close = difflib.get_close_matches(part, fields, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(f"invalid sweep: space.{key}: unknown key {part!r}{hint}")
            cur = fields[part].annotation
        elif typing.get_origin(cur) is dict and i == len(path) - 1:
            cur = typing.get_args(cur)[1]  # one entry of a mapping (episode.scenario_weights.x)
        else:
            raise ConfigError(f"invalid sweep: space.{key}: {'.'.join(path[:i])} holds no key {part!r}")
    if isinstance(cur, type) and issubclass(cur, BaseModel) or typing.get_origin(cur) is dict:
        raise ConfigError(f"invalid sweep: space.{key}: names a section, not a value")
    return cur


def _has(data: dict, path: list[str]) -> bool:
    for part in path:
        if not isinstance(data, dict) or part not in data:
            return False
        data = data[part]
    return True


def _nested(key: str, value) -> dict:
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


class Sweep:
    """A validated sweep file with its resolved base configs."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.cfg: SweepConfig = validate(SweepConfig, read_yaml(self.path), str(self.path))
        self.study = self.cfg.study or self.path.stem
        if not all(c.isalnum() or c in "_.-" for c in self.study):
            raise ConfigError(f"invalid sweep {self.path}: the file's stem {self.study!r} cannot name a study; "
                              f"set study:")
        self.train_path = Path(self.cfg.train_config or DEFAULT_TRAIN_CONFIG)
        data = strip_version(read_yaml(DEFAULT_TRAIN_CONFIG), TRAIN_SCHEMA_VERSION, str(DEFAULT_TRAIN_CONFIG), "training")
        if self.train_path != DEFAULT_TRAIN_CONFIG:  # a partial training YAML over the default
            data = deep_merge(data, strip_version(read_yaml(self.train_path), TRAIN_SCHEMA_VERSION,
                                                  str(self.train_path), "training"))
        # a trial keeps its periodic best (no finalists): the objective below scores that model
        # on the episodes it was picked on, the same for every trial, at no extra episodes
        data = deep_merge(data, {"eval": {"finalists": 1}})
        self.train_data = deep_merge(data, {**self.cfg.overrides, "total_timesteps": self.cfg.budget_steps})
        base = validate(TrainConfig, self.train_data, f"{self.train_path} (with the sweep's overrides)")
        env_path = self.cfg.env_config or base.env_config
        self.env_data = (strip_version(read_yaml(config_path(env_path)), ENV_SCHEMA_VERSION, str(env_path), "env")
                         if env_path else {})
        self._env_source = str(env_path or "configs/env/default.yaml")
        self.train_keys = {k: p for k, p in self.cfg.space.items() if not k.startswith(ENV_PREFIX)}
        self.env_keys = {k: p for k, p in self.cfg.space.items() if k.startswith(ENV_PREFIX)}
        self._check_space()
        self.train_cfg({})  # the base itself (its env partial included)

    def _check_space(self) -> None:
        for key, p in self.cfg.space.items():
            if key.split(".")[0] in RESERVED:
                raise ConfigError(f"invalid sweep {self.path}: space.{key}: set by the sweep file's "
                                  f"{RESERVED[key.split('.')[0]]}, not searchable")
            env = key.startswith(ENV_PREFIX)
            ann = _leaf(EnvConfig if env else TrainConfig, key.removeprefix(ENV_PREFIX).split("."), key)
            if not env and _has(self.cfg.overrides, key.split(".")):
                raise ConfigError(f"invalid sweep {self.path}: space.{key}: also fixed under overrides; "
                                  f"search it or fix it, not both")
            if ann is int and p.kind == "float":
                raise ConfigError(f"invalid sweep {self.path}: space.{key}: the key takes integers; "
                                  f"give low/high as integers")
            for v in p.probes():
                try:
                    self.train_cfg({key: v})
                except ConfigError as exc:
                    raise ConfigError(f"invalid sweep {self.path}: space.{key}: the value {v!r} is refused:\n"
                                      f"{exc}") from None

    def env_partial(self, params: dict) -> dict:
        data = self.env_data
        for k, v in params.items():
            if k.startswith(ENV_PREFIX):
                data = deep_merge(data, _nested(k.removeprefix(ENV_PREFIX), v))
        return data

    def train_cfg(self, params: dict) -> tuple[TrainConfig, EnvConfig]:
        """The trial's validated training and env configs."""
        from sonarfollow.envs.config import load_env_config

        data = self.train_data
        for k, v in params.items():
            if not k.startswith(ENV_PREFIX):
                data = deep_merge(data, _nested(k, v))
        cfg = validate(TrainConfig, data, f"{self.train_path} (with the sweep's values)")
        env = load_env_config(overrides=self.env_partial(params))
        return cfg, env

    def seeds(self, cfg: TrainConfig) -> int:
        return self.cfg.objective.seeds or cfg.eval.seeds

    def fingerprint(self) -> str:
        """What makes a study's trials comparable: the space, the objective and what each trial
        trains (the base configs' contents, wherever they are). A rerun may raise the number of
        trials or change the sampler, the pruner, the workers' timing or the reports."""
        spec = self.cfg.model_dump(mode="json", include={"space", "objective", "budget_steps", "overrides"})
        spec.update(base_train=self.train_data, base_env=self.env_data)
        return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def folder(self, runs_dir: str | Path) -> Path:
        return Path(runs_dir) / f"sweep__{self.study}"

    def trial_name(self, number: int) -> str:
        return f"{self.study}-t{number:04d}"


def load_sweep(path: str | Path) -> Sweep:
    """Validated sweep file; every searched key and its bounds are checked against the configs."""
    return Sweep(path)


# -- the objective ---------------------------------------------------------------------------------
def objective_value(summary: dict, metric: str) -> float:
    """The metric (signed so that higher is better) with model selection's collision and loss
    penalties: ``evaluation.score.score`` itself for ``score``."""
    if metric == "score":
        return score(summary)
    value = rms_or_worst(summary) if metric == "in_beam_rms_m" else summary[metric]
    return METRIC_SIGN[metric] * value + penalties(summary)


def validation_objective(model: str | Path, env_cfg: EnvConfig, seeds: int, metric: str) -> tuple[float, dict]:
    """A model's objective on the validation episodes."""
    from sonarfollow.evaluation.evaluate import summarise
    from sonarfollow.agents.ppo import PolicyAgent
    from sonarfollow.evaluation.score import run_suite_with

    s = summarise(run_suite_with(PolicyAgent.load(model), env_cfg, seeds), bootstrap=0)
    return objective_value(s, metric), s


def _write_yaml(data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(yaml.safe_dump(data, sort_keys=False))
    os.replace(tmp, path)


def write_train_yaml(cfg: TrainConfig, env_partial: dict, path: Path, header: str) -> Path:
    """A training YAML (and, if the env differs from the default, its partial env YAML beside
    it, ``<name>.env.yaml``, referred to by the path as given)."""
    data = cfg.model_dump(mode="json")
    env_path = path.with_name(path.stem + ".env.yaml")
    if env_partial:
        _write_yaml(env_partial, env_path)
        data["env_config"] = str(env_path)
    else:
        data["env_config"] = None
    _write_yaml(data, path)
    path.write_text(f"# {header}\n" + path.read_text())
    return path


class _Surplus(Exception):
    """A trial started by a worker that raced another for the study's last trial."""


def _run_trial(trial, sweep: Sweep, folder: Path) -> float:
    import optuna

    from sonarfollow.training.train import train

    mine = trial.number
    trials = trial.study.get_trials(deepcopy=False)
    ahead = [t for t in trials if t.number < mine and t.state in
             (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED, optuna.trial.TrialState.RUNNING,
              optuna.trial.TrialState.WAITING)]
    if len(ahead) >= sweep.cfg.trials:
        trial.set_user_attr("surplus", True)
        raise _Surplus(f"trial {mine}: the study already has its {sweep.cfg.trials} trials")
    params = {k: p.suggest(trial, k) for k, p in sweep.cfg.space.items()}
    cfg, env_cfg = sweep.train_cfg(params)
    name = sweep.trial_name(mine)
    (frozen,) = [t for t in trials if t.number == mine]
    retried = optuna.storages.RetryHeartbeatStaleTrialCallback.retried_trial_number(frozen)
    print(f"sweep {sweep.study}: trial {mine} starts on {socket.gethostname()}:{os.getpid()}"
          + (f" (retry of trial {retried})" if retried is not None else "") + f": {params}", flush=True)
    trial.set_user_attr("host", socket.gethostname())
    trial.set_user_attr("pid", os.getpid())
    trial.set_user_attr("train_config", cfg.model_dump(mode="json"))
    trial.set_user_attr("env_partial", sweep.env_partial(params))
    cfg_path = write_train_yaml(cfg, sweep.env_partial(params), (folder / "trials" / f"{name}.yaml").resolve(),
                                f"sweep {sweep.study}, trial {mine}: {json.dumps(params)}")

    curve: list[list] = []

    def on_eval(step: int, sc: float) -> None:
        trial.report(sc, step)
        curve.append([step, sc])
        if trial.should_prune():
            raise optuna.TrialPruned(f"score {sc:.4f} at step {step}")

    try:
        run_dir = train(cfg_path, runs_dir=folder, final_eval=sweep.cfg.final_report, workers=1, on_eval=on_eval)
    except optuna.TrialPruned as exc:
        runs = sorted(folder.glob(f"{ENV_ID}__{name}__*"))
        if runs:  # the run folder says why it stopped
            meta_path = runs[-1] / "meta.json"
            meta = read_json(meta_path)
            meta["pruned"] = {"reason": str(exc), "curve": curve}
            write_json(meta_path, meta)
            trial.set_user_attr("run_dir", str(runs[-1]))
        raise
    trial.set_user_attr("run_dir", str(run_dir))
    value, s = validation_objective(run_dir / "best_model.zip", env_cfg, sweep.seeds(cfg), sweep.cfg.objective.metric)
    meta = read_json(run_dir / "meta.json")
    trial.set_user_attr("metrics", {k: s[k] for k in METRIC_SIGN if k in s} | {
        "left_behind_rate": s["left_behind_rate"], "collision_rate": s["collision_rate"], "lost_rate": s["lost_rate"]})
    trial.set_user_attr("best_step", meta.get("best_step"))
    trial.set_user_attr("train_seconds", meta.get("train_seconds"))
    return value


# -- the study -------------------------------------------------------------------------------------
STORAGE_ENV = "SONARFOLLOW_SWEEP_STORAGE"
"""The storage URL when no ``--storage`` is given (before the SQLite default)."""
# Masks for a URL's password wherever it shows, parsed or not: scheme://user:PASSWORD@ (to the
# last @ before a space, as a password may hold an unencoded @ or :) and password=PASSWORD (a
# query's, or a libpq connection string's, quoted or not)
_USER_PASSWORD = re.compile(r"(\w[\w+.-]*:/*[^:/@\s]*:)\S*@")
_KEY_PASSWORD = re.compile(r"(\bpassword\s*=\s*)('(?:[^'\\]|\\.)*'|[^&\s'\"]*)", re.IGNORECASE)


def default_storage(runs_dir: str | Path) -> str:
    return f"sqlite:///{Path(runs_dir) / 'sweeps.db'}"


def resolve_storage(storage: str | None, runs_dir: str | Path) -> str:
    """``--storage``, else ``$SONARFOLLOW_SWEEP_STORAGE``, else ``sqlite:///<runs_dir>/sweeps.db``."""
    return storage or os.environ.get(STORAGE_ENV) or default_storage(runs_dir)


def storage_url(url: str):
    """The storage URL as SQLAlchemy is given it. A bare ``postgresql://`` (or ``postgres://``)
    URL means psycopg2, the sweep extra's driver (SQLAlchemy 2 alone takes it for psycopg 3); an
    explicit driver (``postgresql+psycopg://``) stays. The password need not be in the URL,
    which the command line (and ``ps``) would show: psycopg2 then passes none, and libpq takes
    ``$PGPASSWORD``, else its password file (``~/.pgpass``, or ``$PGPASSFILE``)."""
    from sqlalchemy.engine import make_url

    u = make_url(url)
    if u.drivername in ("postgresql", "postgres"):
        u = u.set(drivername="postgresql+psycopg2")
    return u


def _holds_studies(u) -> bool:
    """Whether the storage has Optuna's tables, found without creating them (nor a SQLite file)."""
    import sqlalchemy

    if (u.get_backend_name() == "sqlite" and u.database not in (None, "", ":memory:") and not u.query.get("uri")
            and not Path(u.database).is_file()):
        return False
    engine = sqlalchemy.create_engine(u)
    try:
        return sqlalchemy.inspect(engine).has_table("studies")
    finally:
        engine.dispose()


def _storage(url: str, w: WorkerConfig, create: bool = True):
    """The study storage; None, with nothing created, if it holds no study and ``create`` is off."""
    import optuna

    try:
        u = storage_url(url)
        if not create and not _holds_studies(u):
            return None
        # Optuna takes the URL as a string (with the password), str.format'ed for its template
        # {SCHEMA_VERSION}: a brace is the URL's own (SQLAlchemy 2.1 encodes them; older may not)
        text = u.render_as_string(hide_password=False).replace("{", "{{").replace("}", "}}")
        return optuna.storages.RDBStorage(
            text, heartbeat_interval=w.heartbeat_s, grace_period=w.grace_s,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=w.max_retries),
            engine_kwargs={"pool_pre_ping": True})
    except Exception as exc:  # SQLAlchemy's own errors: bad URL, server down, missing driver
        raise RuntimeError(f"cannot open the study storage {_safe(url)}: {type(exc).__name__}: "
                           f"{_mask(str(exc))}") from None


def _mask(text: str) -> str:
    """Text with the password of every URL in it masked (``user:***@``, ``password=***``)."""
    return _KEY_PASSWORD.sub(r"\1***", _USER_PASSWORD.sub(r"\1***@", text))


def _safe(url: str) -> str:
    """A storage URL without its password: SQLAlchemy's rendering if it parses, and in any case
    masked by pattern, so that no URL, parsed or not, shows its password."""
    from sqlalchemy.engine import make_url

    try:
        url = make_url(url).render_as_string(hide_password=True)
    except Exception:
        pass
    return _mask(url)


def open_study(sweep: Sweep, storage: str, create: bool = True):
    """Create (or only load: nothing created) the sweep's study; refuse a study made from a
    different sweep."""
    import optuna

    st = _storage(storage, sweep.cfg.workers, create)
    if create:
        study = optuna.create_study(study_name=sweep.study, storage=st, direction="maximize", load_if_exists=True)
    else:
        try:
            study = None if st is None else optuna.load_study(study_name=sweep.study, storage=st)
        except KeyError:
            study = None
        if study is None:
            raise FileNotFoundError(f"no study {sweep.study!r} in {_safe(storage)}")
    fp = sweep.fingerprint()
    have = study.user_attrs.get(STUDY_ATTR)
    if have is None and create:
        study.set_user_attr(STUDY_ATTR, {"fingerprint": fp, "sweep": sweep.cfg.model_dump(mode="json")})
    elif have is None or have["fingerprint"] != fp:
        raise ConfigError(f"study {sweep.study!r} in {_safe(storage)} was made from a different sweep (space, "
                          f"objective, budget, overrides or base configs differ): set another study: name in "
                          f"{sweep.path} to start a new one")
    return study


def _make_sampler(sweep: Sweep):
    """The sweep's sampler, its generator seeded anew for each trial from (seed, trial number):
    one worker draws the same values on every run of a sweep, and concurrent workers, whose
    trials have distinct numbers, never draw alike."""
    import optuna

    s = sweep.cfg.sampler

    def make(seed: int):
        if s.kind == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=s.startup_trials, constant_liar=True)

    class TrialSeeded(optuna.samplers.BaseSampler):
        def __init__(self):
            self._inner = make(sweep.cfg.seed)

        def before_trial(self, study, trial):
            self._inner = make(int(np.random.SeedSequence([sweep.cfg.seed, trial.number]).generate_state(1)[0]))
            self._inner.before_trial(study, trial)

        def infer_relative_search_space(self, study, trial):
            return self._inner.infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self._inner.sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self._inner.sample_independent(study, trial, param_name, param_distribution)

        def after_trial(self, study, trial, state, values):
            self._inner.after_trial(study, trial, state, values)

    return TrialSeeded()


def _make_pruner(sweep: Sweep):
    import optuna

    p = sweep.cfg.pruner
    if p.kind == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=p.startup_trials, n_warmup_steps=p.warmup_steps)
    if p.kind == "threshold":
        return optuna.pruners.ThresholdPruner(lower=p.lower, n_warmup_steps=p.warmup_steps)
    return optuna.pruners.NopPruner()


def _counts(study) -> dict[str, int]:
    from collections import Counter

    return Counter(t.state.name for t in study.get_trials(deepcopy=False))


def run_sweep(config: str | Path, storage: str | None = None, runs_dir: str | Path = "runs") -> Path:
    """One worker: run trials until the study has its number of finished trials (waiting for
    other workers' running trials, which a dead worker may hand back); then the results."""
    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    sweep = load_sweep(config)  # everything is checked before a trial runs
    folder = sweep.folder(runs_dir)
    folder.mkdir(parents=True, exist_ok=True)
    storage = resolve_storage(storage, runs_dir)
    study = open_study(sweep, storage)
    study.sampler, study.pruner = _make_sampler(sweep), _make_pruner(sweep)
    target, waiting_said, errors = sweep.cfg.trials, False, 0
    n = _counts(study)
    print(f"sweep {sweep.study}: worker {socket.gethostname()}:{os.getpid()} on {_safe(storage)}, "
          f"{n['COMPLETE'] + n['PRUNED']}/{target} trials done", flush=True)
    while True:
        optuna.storages.fail_stale_trials(study)
        n = _counts(study)
        done = n["COMPLETE"] + n["PRUNED"]
        if done >= target:
            break
        if done + n["RUNNING"] >= target:  # the rest is running elsewhere: stay to take back a dead one's
            if not waiting_said:
                print(f"sweep {sweep.study}: {done}/{target} trials done, waiting for {n['RUNNING']} running "
                      f"on other workers", flush=True)
                waiting_said = True
            time.sleep(sweep.cfg.workers.heartbeat_s)
            continue
        waiting_said = False
        study.optimize(lambda t: _run_trial(t, sweep, folder), n_trials=1, catch=(_Surplus, ConfigError))
        last = max(study.get_trials(deepcopy=False), key=lambda t: t.number)
        errors = errors + 1 if last.state == optuna.trial.TrialState.FAIL and not last.user_attrs.get("surplus") else 0
        if errors >= 3:
            raise RuntimeError(f"sweep {sweep.study}: 3 trials in a row failed; see the log above")
        write_results(study, sweep, folder, quiet=True)
    write_results(study, sweep, folder)
    return folder


# -- results ---------------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def write_results(study, sweep: Sweep, folder: Path, quiet: bool = False) -> Path:
    """``results.md`` and ``results.csv`` (every trial), and the Optuna plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna

    trials = study.get_trials(deepcopy=False)
    keys = list(sweep.cfg.space)
    shown = ("track_err_median_m", "left_behind_rate", "in_band", "collision_rate", "lost_rate")
    cols = ["trial", "state", "objective", *shown, *keys,
            "best_step", "retry_of", "host", "run_dir"]
    rows = []
    for t in trials:
        m = t.user_attrs.get("metrics", {})
        rows.append({"trial": t.number, "state": t.state.name.lower(), "objective": t.value,
                     **{k: m.get(k) for k in shown},
                     **{k: t.params.get(k) for k in keys}, "best_step": t.user_attrs.get("best_step"),
                     "retry_of": t.system_attrs.get("failed_trial"), "host": t.user_attrs.get("host"),
                     "run_dir": t.user_attrs.get("run_dir")})
    with open(folder / "results.csv.tmp", "w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        w.writerows(rows)
    os.replace(folder / "results.csv.tmp", folder / "results.csv")

    done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = max(done, key=lambda t: t.value) if done else None
    lines = [f"# Sweep {sweep.study}", "",
             f"{len(done)} complete, {sum(t.state.name == 'PRUNED' for t in trials)} pruned, "
             f"{sum(t.state.name == 'FAIL' for t in trials)} failed of {sweep.cfg.trials} wanted; objective: "
             f"{sweep.cfg.objective.metric} on the validation episodes with model selection's penalties "
             f"(higher is better; a pruned trial's is its last evaluation's score).", ""]
    if best is not None:
        lines += [f"Best: trial {best.number}, objective {best.value:.4f}, {json.dumps(best.params)}", ""]
    lines += ["| " + " | ".join(cols[:-1]) + " |", "|" + "---|" * (len(cols) - 1)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in cols[:-1]) + " |" for r in rows]
    notes = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for fname, plot in (("optimization_history.png", lambda: optuna.visualization.matplotlib
                             .plot_optimization_history(study)),
                            ("param_importances.png", lambda: optuna.visualization.matplotlib.plot_param_importances(
                                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()))):
            try:
                ax = plot()
                ax.figure.savefig(folder / fname, dpi=100, bbox_inches="tight")
                plt.close(ax.figure)
                notes.append(f"![{fname}]({fname})")
            except Exception as exc:  # too few trials, or values that do not vary: the table stands alone
                notes.append(f"{fname}: not drawn ({type(exc).__name__}: {exc})")
                plt.close("all")
    lines += ["", *notes, ""]
    tmp = folder / "results.md.tmp"
    tmp.write_text("\n".join(lines))
    os.replace(tmp, folder / "results.md")
    if not quiet:
        print(f"sweep {sweep.study}: {len(done)} complete; results in {folder / 'results.md'}")
    return folder / "results.md"


def write_best(config: str | Path, out: str | Path, storage: str | None = None, runs_dir: str | Path = "runs") -> Path:
    """The best complete trial's config as a training YAML (refreshing the results too)."""
    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    sweep = load_sweep(config)
    study = open_study(sweep, resolve_storage(storage, runs_dir), create=False)
    done = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
    if not done:
        raise RuntimeError(f"study {sweep.study!r} has no complete trial yet")
    best = max(done, key=lambda t: t.value)
    cfg = validate(TrainConfig, best.user_attrs["train_config"], f"trial {best.number} of study {sweep.study}")
    path = write_train_yaml(cfg, best.user_attrs["env_partial"], Path(out),
                            f"best of sweep {sweep.study}: trial {best.number}, objective {best.value:.6f} "
                            f"({sweep.cfg.objective.metric}), {json.dumps(best.params)}")
    folder = sweep.folder(runs_dir)
    folder.mkdir(parents=True, exist_ok=True)
    write_results(study, sweep, folder)
    print(f"best trial {best.number} (objective {best.value:.4f}) written to {path}")
    return path
