"""The batched ``SonarFollow-v0`` (:class:`sonarfollow.envs.batch.SonarFollowVectorEnv`) behind
stable-baselines3's ``VecEnv`` API, for PPO.

It gives what ``make_vec_env(SonarFollowEnv, n_envs=N, seed=s, wrapper_class=...)`` gives under
``DummyVecEnv`` or ``SubprocVecEnv`` — the same observations, rewards, dones and infos for the
same actions (tested bit for bit), so a training run is the same run whichever builds its envs:

* env i is seeded ``s + i`` at the first reset after ``seed(s)``, later resets continue its
  generator; the action space of env i is seeded ``s + i`` as ``make_vec_env`` does;
* SB3's autoreset: a finished env is reset in the same step, the episode's last observation in
  ``info["terminal_observation"]``, ``info["TimeLimit.truncated"]`` set;
* ``info["episode"]`` (return, length, wall time) at an episode's end, as SB3's ``Monitor``
  writes it (PPO logs ``ep_rew_mean`` from it);
* ``privileged=True``: the observation followed by the critic's privileged inputs, exactly what
  :class:`sonarfollow.agents.asymmetric.PrivilegedObservation` appends (the same function).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from sonarfollow.agents.asymmetric import PRIVILEGED, privileged
from sonarfollow.common.children import die_with_parent
from sonarfollow.envs.batch import SonarFollowVectorEnv
from sonarfollow.envs.config import EnvConfig


class BatchedVecEnv(VecEnv):
    """``n_envs`` SonarFollow envs in this process as one SB3 ``VecEnv``; see the module doc."""

    def __init__(self, n_envs: int, config: EnvConfig | str | None = None, overrides: dict | None = None,
                 scenario: str | None = None, privileged: bool = False):
        self.batch = SonarFollowVectorEnv(n_envs, config=config, overrides=overrides, scenario=scenario,
                                          autoreset_mode=AutoresetMode.SAME_STEP)
        base = self.batch.single_observation_space
        self.privileged = bool(privileged)
        self._duration = self.batch.cfg.episode.duration_s
        if self.privileged:
            k = len(PRIVILEGED)
            obs_space = spaces.Box(np.concatenate([base.low, np.full(k, -4.0, np.float32)]),
                                   np.concatenate([base.high, np.full(k, 4.0, np.float32)]), dtype=np.float32)
            self.n_actor_inputs = base.shape[0]
        else:
            obs_space = base
        super().__init__(n_envs, obs_space, self.batch.single_action_space)
        self.metadata = self.batch.envs[0].metadata
        self._actions: np.ndarray | None = None
        self._ep_return = np.zeros(n_envs, dtype=np.float64)
        self._ep_len = np.zeros(n_envs, dtype=np.int64)
        self._t0 = time.time()

    # -- observations ----------------------------------------------------------------------------
    def _with_privileged(self, obs: np.ndarray, infos: Sequence[dict]) -> np.ndarray:
        if not self.privileged:
            return obs
        extra = np.stack([privileged(info, self._duration) for info in infos])
        return np.concatenate([obs, extra], axis=1).astype(np.float32)

    def _one_with_privileged(self, obs: np.ndarray, info: dict) -> np.ndarray:
        if not self.privileged:
            return obs
        return np.concatenate([obs, privileged(info, self._duration)]).astype(np.float32)

    # -- the VecEnv API --------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        """Env i's next reset uses ``seed + i``; its action space is seeded ``seed + i`` too."""
        if seed is not None:
            for i in range(self.num_envs):
                self.batch.envs[i].action_space.seed(seed + i)
        return super().seed(seed)

    def reset(self):
        if any(o != self._options[0] for o in self._options):
            raise ValueError("BatchedVecEnv resets all its envs with one set of options; got different ones "
                             f"per env: {self._options}")
        obs, infos = self.batch.reset_each(seed=list(self._seeds), options=self._options[0] or None)
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        self._ep_return[:] = 0.0
        self._ep_len[:] = 0
        return self._with_privileged(obs, infos)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rewards, term, trunc, infos = self.batch.step_each(self._actions)
        self._actions = None
        self._ep_return += rewards
        self._ep_len += 1
        dones = term | trunc
        out_infos: list[dict[str, Any]] = []
        now = time.time()
        for i, info in enumerate(infos):
            if dones[i]:
                final_obs, final_info = info["final_obs"], info["final_info"]
                self.reset_infos[i] = {k: v for k, v in info.items() if k not in ("final_obs", "final_info")}
                info = dict(final_info)
                info["episode"] = {"r": round(float(self._ep_return[i]), 6), "l": int(self._ep_len[i]),
                                   "t": round(now - self._t0, 6)}
                info["terminal_observation"] = self._one_with_privileged(final_obs, final_info)
                self._ep_return[i] = 0.0
                self._ep_len[i] = 0
            info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            out_infos.append(info)
        if self.privileged:
            obs = self._with_privileged(obs, [self.reset_infos[i] if dones[i] else out_infos[i]
                                              for i in range(self.num_envs)])
        return obs, rewards.astype(np.float32), dones, out_infos

    def close(self) -> None:
        self.batch.close()

    def _targets(self, indices: VecEnvIndices) -> list:
        return [self.batch.envs[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._targets(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._targets(indices)]


def _worker(remote, parent_remote, parent_pid: int, n_envs: int, kwargs: dict) -> None:
    """One worker process: a :class:`BatchedVecEnv` over its slice of the envs."""
    parent_remote.close()
    die_with_parent(parent_pid)
    venv = BatchedVecEnv(n_envs, **kwargs)
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                venv.step_async(data)
                remote.send(venv.step_wait())
            elif cmd == "reset":
                venv._options = data
                remote.send((venv.reset(), venv.reset_infos))
            elif cmd == "seed":
                remote.send(venv.seed(data))
            elif cmd == "call":
                name, args, kw, indices = data
                remote.send(getattr(venv, name)(*args, indices=indices, **kw))
            elif cmd == "close":
                venv.close()
                remote.send(None)
                break
            else:
                raise ValueError(f"unknown command {cmd!r} for a batched env worker")
    except EOFError:  # the parent went away
        pass
    finally:
        remote.close()


class SubprocBatchedVecEnv(VecEnv):
    """``n_envs`` SonarFollow envs in ``workers`` processes, each stepping its slice as one
    :class:`BatchedVecEnv` (one pipe round trip per worker per step, not one per env).

    Env i is the same env as env i of ``BatchedVecEnv(n_envs)`` (seed ``s + i``, the same
    observations bit for bit): how many workers step them changes the speed, not the results.
    The workers die with the process that made them (``common/children.py``).
    """

    def __init__(self, n_envs: int, workers: int, config: EnvConfig | str | None = None,
                 overrides: dict | None = None, scenario: str | None = None, privileged: bool = False,
                 start_method: str = "fork"):
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= n_envs:
            raise ValueError(f"workers must be an integer in [1, n_envs={n_envs}], got {workers!r}")
        # the parent builds one env to know the spaces (and to refuse a bad config before forking)
        probe = BatchedVecEnv(1, config=config, overrides=overrides, scenario=scenario, privileged=privileged)
        probe.close()
        self.num_envs = n_envs  # for the workers' get_attr("render_mode") in VecEnv.__init__
        base, extra = divmod(n_envs, workers)
        self.sizes = [base + (1 if j < extra else 0) for j in range(workers)]
        self.offsets = [sum(self.sizes[:j]) for j in range(workers)]
        ctx = mp.get_context(start_method)
        kwargs = {"config": config, "overrides": overrides, "scenario": scenario, "privileged": privileged}
        self.remotes, self.processes = [], []
        for n in self.sizes:
            remote, work_remote = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(work_remote, remote, os.getpid(), n, kwargs), daemon=True)
            proc.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(proc)
        self.closed = False
        self._waiting = False
        super().__init__(n_envs, probe.observation_space, probe.action_space)
        self.metadata = probe.metadata

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        for remote, off in zip(self.remotes, self.offsets):
            remote.send(("seed", None if seed is None else seed + off))
        return [s for remote in self.remotes for s in remote.recv()]

    def reset(self):
        for remote, off, n in zip(self.remotes, self.offsets, self.sizes):
            remote.send(("reset", self._options[off:off + n]))
        results = [remote.recv() for remote in self.remotes]
        self.reset_infos = [info for _, infos in results for info in infos]
        self._reset_options()
        return np.concatenate([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        for remote, off, n in zip(self.remotes, self.offsets, self.sizes):
            remote.send(("step", actions[off:off + n]))
        self._waiting = True

    def step_wait(self):
        if not self._waiting:
            raise RuntimeError("step_wait() without step_async()")
        results = [remote.recv() for remote in self.remotes]
        self._waiting = False
        obs, rews, dones, infos = zip(*results)
        return np.concatenate(obs), np.concatenate(rews), np.concatenate(dones), [i for part in infos for i in part]

    def close(self) -> None:
        if self.closed:
            return
        if self._waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for remote in self.remotes:
            remote.recv()
        for proc in self.processes:
            proc.join()
        self.closed = True

    def _call(self, name: str, indices: VecEnvIndices, *args, **kw) -> list[Any]:
        """``name`` on the envs of ``indices``, each asked of the worker that holds it."""
        out: list[Any] = []
        for i in self._get_indices(indices):
            j = max(k for k, off in enumerate(self.offsets) if off <= i)
            self.remotes[j].send(("call", (name, args, kw, [i - self.offsets[j]])))
            out.extend(self.remotes[j].recv())
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._call("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", indices, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._call("env_method", indices, method_name, *method_args, **method_kwargs)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_batched(n_envs: int, workers: int = 1, **kwargs) -> VecEnv:
    """``n_envs`` batched envs in this process (``workers`` 1) or split over ``workers``
    processes; the same envs and results either way."""
    if workers == 1:
        return BatchedVecEnv(n_envs, **kwargs)
    return SubprocBatchedVecEnv(n_envs, workers, **kwargs)
