"""``SonarFollow-v0`` as a Gymnasium ``VectorEnv``: N followers stepped together in one process.

``gymnasium.make_vec("SonarFollow-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds :class:`SonarFollowVectorEnv`; ``sonarfollow.training.vec_env.BatchedVecEnv`` puts the same
batch behind stable-baselines3's ``VecEnv`` API.

What is batched and what is not (measured, ``sonarfollow bench``): the N worlds share one
configuration (loaded and validated once), one action array is checked and clipped for all of
them at once, and the observations are written straight into one preallocated ``(N, n)`` array
— no subprocesses, no pipes, no pickling of observations and infos per step, which is what an
8-env ``SubprocVecEnv`` spends most of its time on. With the compiled core the whole batch steps
in one compiled call (``_core.step_envs``, ``envs/csrc/_batch.c``: per env the period, the readings,
the rewards, the info dict and the observation row); each world keeps its own pymunk space (one
filtered space for all would have to put every world at the same coordinates to stay bit-exact,
and its broadphase then costs more than separate spaces: measured). Env i of the batch is the
single env's step, so the trajectories are bit for bit those of the single env (tested), not
equal within a tolerance.

Seeding: ``reset(seed=s)`` seeds env i with ``s + i`` — what ``make_vec_env(seed=s)`` does for
its env i — and a list of seeds gives each env its own. Later resets (autoreset) continue each
env's own generator, as a single env's unseeded ``reset()`` does.

Autoreset (``autoreset_mode``): ``NEXT_STEP`` (Gymnasium's default: the step after an episode's
end resets that env, its action ignored, reward 0) or ``SAME_STEP`` (reset at once; the last
observation and info of the episode in ``infos["final_obs"]`` / ``infos["final_info"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sonarfollow.envs import core
from sonarfollow.envs.config import EnvConfig, load_env_config
from sonarfollow.envs.sonar_follow import SonarFollowEnv, real_actions

AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


class SonarFollowVectorEnv(VectorEnv):
    """``num_envs`` copies of ``SonarFollow-v0`` (see :class:`SonarFollowEnv` for the spaces,
    rewards and episode ends), stepped together.

    Arguments: ``num_envs`` (≥ 1); ``config``, ``overrides``, ``scenario`` as for the single env
    (one configuration for all); ``autoreset_mode`` (an :class:`AutoresetMode` or its value,
    ``NEXT_STEP`` or ``SAME_STEP``).

    ``step(actions)``: ``actions`` of shape ``(num_envs, 2)``, clipped to [−1, 1] like the single
    env; a wrong shape or a non-finite value raises ``ValueError`` naming the env. ``infos`` are
    Gymnasium's dict of per-env arrays with ``_key`` masks. :meth:`step_each` is the same step
    with the infos as a list of the single env's dicts (what the SB3 adapter uses).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, config: EnvConfig | str | None = None, overrides: dict | None = None,
                 scenario: str | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 max_episode_steps: int | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_episode_steps is not None:
            raise ValueError("SonarFollow-v0 truncates at episode.duration_s; set that (overrides) "
                             f"instead of max_episode_steps={max_episode_steps!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in AUTORESET_MODES:
            raise ValueError(f"autoreset_mode {autoreset_mode!r} not supported; allowed: "
                             f"{[m.value for m in AUTORESET_MODES]}")
        if isinstance(config, EnvConfig):
            if overrides:
                raise ValueError("pass overrides with a config path, not with an EnvConfig object")
            cfg = config
        else:
            cfg = load_env_config(config, overrides)  # validated once for the whole batch
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.envs = [SonarFollowEnv(cfg, scenario=scenario) for _ in range(self.num_envs)]
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.render_mode = None
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n_obs = self.single_observation_space.shape[0]
        self._obs = np.zeros((self.num_envs, n_obs), dtype=np.float32)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._started = False
        self._consts = self._compiled_consts()

    def _compiled_consts(self) -> tuple | None:
        """What ``_core.step_envs`` (the whole batch's step in one compiled call, ``envs/csrc/_batch.c``)
        needs of the shared configuration (the single env's), or None: each env steps itself."""
        return self.envs[0]._consts

    # ------------------------------------------------------------------------------------------
    def _seeds(self, seed) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"reset got {len(seeds)} seeds for {n} envs")
        return [None if s is None else int(s) for s in seeds]

    def reset_each(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every env; returns the observations ``(num_envs, n)`` and the list of infos."""
        infos = []
        for i, (env, s) in enumerate(zip(self.envs, self._seeds(seed))):
            obs, info = env.reset(seed=s, options=options)
            self._obs[i] = obs
            infos.append(info)
        self._done[:] = False
        self._started = True
        return self._obs.copy(), infos

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            self._np_random_seed = int(seed)
        obs, infos = self.reset_each(seed=seed, options=options)
        return obs, self._vector_infos(infos)

    def _check_actions(self, actions) -> list[list[float]]:
        a = real_actions(actions)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) (left, right duty per env), got {a.shape}")
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"action of env {i} must be finite, got {a[i].tolist()}")
        return np.clip(a, -1.0, 1.0).tolist()

    def step_each(self, actions):
        """One step of every env: ``(obs, rewards, terminations, truncations, infos)`` with the
        infos as a list of per-env dicts. Under ``SAME_STEP`` a finished env's info holds
        ``final_obs`` and ``final_info`` and its observation is the new episode's first."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        acts = self._check_actions(actions)
        n = self.num_envs
        rewards, term, trunc = [0.0] * n, [False] * n, [False] * n  # to arrays once, at the end
        infos: list[dict] = []
        same_step = self.autoreset_mode is AutoresetMode.SAME_STEP
        obs_buf, done = self._obs, self._done
        if self._consts is not None:  # every env's step_clipped in one compiled call
            stepped = core.compiled.step_envs(self.envs, acts, (~done).tolist(), obs_buf, self._consts)
            for i, env in enumerate(self.envs):
                if done[i]:  # NEXT_STEP: this step is the reset
                    obs, info = env.reset()
                    done[i] = False
                    obs_buf[i] = obs
                else:
                    rewards[i], term[i], trunc[i], info = stepped[i]
                    if term[i] or trunc[i]:
                        if same_step:
                            final_obs, final_info = obs_buf[i].copy(), info
                            obs, info = env.reset()
                            info = {**info, "final_obs": final_obs, "final_info": final_info}
                            obs_buf[i] = obs
                        else:
                            done[i] = True
                infos.append(info)
            return (obs_buf.copy(), np.array(rewards, dtype=np.float64), np.array(term, dtype=bool),
                    np.array(trunc, dtype=bool), infos)
        for i, env in enumerate(self.envs):
            if done[i]:  # NEXT_STEP: this step is the reset
                obs, info = env.reset()
                done[i] = False
            else:
                obs, r, t, u, info = env.step_clipped(*acts[i])
                rewards[i], term[i], trunc[i] = r, t, u
                if t or u:
                    if same_step:
                        final_obs, final_info = obs, info
                        obs, info = env.reset()
                        info = {**info, "final_obs": final_obs, "final_info": final_info}
                    else:
                        done[i] = True
            obs_buf[i] = obs
            infos.append(info)
        return (obs_buf.copy(), np.array(rewards, dtype=np.float64), np.array(term, dtype=bool),
                np.array(trunc, dtype=bool), infos)

    def step(self, actions):
        obs, rewards, term, trunc, infos = self.step_each(actions)
        return obs, rewards, term, trunc, self._vector_infos(infos)

    def _vector_infos(self, infos: list[dict]) -> dict[str, Any]:
        """Gymnasium's dict of per-env arrays with ``_key`` masks (``VectorEnv._add_info`` env by
        env, its reference), built key by key (:func:`batch_infos`; a test holds them equal)."""
        out = batch_infos(infos, self.num_envs)
        if out is None:  # a key with a dict in one env and not in another: the reference's own way
            out = {}
            for i, info in enumerate(infos):
                out = self._add_info(out, info, i)
        return out

    def close_extras(self, **kwargs) -> None:
        for env in self.envs:
            env.close()



_SCALARS = (int, float, bool)


def batch_infos(infos: list[dict], num_envs: int) -> dict[str, Any] | None:
    """What ``VectorEnv._add_info`` gives for the infos of envs 0..n−1 in turn — the same keys in
    the same order, the same dtypes and values, the same masks — one array per key instead of one
    assignment per env and key; None if some key holds a dict in one env and not in another."""
    if num_envs and len(infos) == num_envs:
        keys = tuple(infos[0])
        if all(tuple(info) == keys for info in infos):  # the common case: every env has every key
            return _uniform_infos(infos, keys, num_envs)
    per_key: dict[str, list[tuple[int, Any]]] = {}
    for i, info in enumerate(infos):
        for key, value in info.items():
            per_key.setdefault(key, []).append((i, value))
    out: dict[str, Any] = {}
    for key, items in per_key.items():
        idx = [i for i, _ in items]
        values = [v for _, v in items]
        first = values[0]
        nested = [isinstance(v, dict) for v in values]
        if key == "final_obs":
            array = np.full(num_envs, fill_value=None, dtype=object)
            for i, v in items:
                array[i] = v
        elif any(nested):
            if not all(nested):
                return None
            sub = [{} for _ in range(num_envs)]
            for i, v in items:
                sub[i] = v
            array = batch_infos(sub, num_envs)
            if array is None:
                return None
        elif type(first) in _SCALARS or issubclass(type(first), np.number):
            array = np.zeros(num_envs, dtype=type(first))
            array[idx] = values
        elif isinstance(first, np.ndarray):
            array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
            for i, v in items:
                array[i] = v
        else:  # tuples, strings, ...: one object each (never unpacked into the array)
            array = np.full(num_envs, fill_value=None, dtype=object)
            for i, v in items:
                array[i] = v
        mask = np.zeros(num_envs, dtype=np.bool_)
        mask[idx] = True
        out[key], out[f"_{key}"] = array, mask
    return out


def _uniform_infos(infos: list[dict], keys: tuple, num_envs: int) -> dict[str, Any] | None:
    """:func:`batch_infos` of infos that all have ``keys``, in that order. Per key the values'
    types are looked at once (``set(map(type, ...))``), not value by value, and the values are
    read as columns (one ``zip`` over the dicts, not one lookup per key and env): this is what
    ``gymnasium.make_vec(...).step`` pays per step on top of the physics."""
    out: dict[str, Any] = {}
    ones = np.ones(num_envs, dtype=np.bool_)
    columns = zip(*[info.values() for info in infos])  # the infos' keys are in the same order
    for key, values in zip(keys, columns):
        kinds = set(map(type, values))
        first = values[0]
        if key == "final_obs":
            array = np.fromiter(values, dtype=object, count=num_envs)
        elif dict in kinds or any(issubclass(k, dict) for k in kinds):
            if not all(issubclass(k, dict) for k in kinds):
                return None
            array = batch_infos(values, num_envs)
            if array is None:
                return None
        elif type(first) in _SCALARS or issubclass(type(first), np.number):
            array = np.zeros(num_envs, dtype=type(first))
            array[:] = values
        elif isinstance(first, np.ndarray):
            array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
            for i, v in enumerate(values):
                array[i] = v
        else:  # one object each, never unpacked (fromiter stores the items themselves)
            array = np.fromiter(values, dtype=object, count=num_envs)
        out[key], out[f"_{key}"] = array, ones.copy()
    return out
