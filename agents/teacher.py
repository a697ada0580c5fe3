"""``sonarfollow teacher``: how much of the lost leader is what two sonars cannot tell.

A *privileged teacher* is a policy whose actor reads the robot's observation **and** the
simulator's truth the asymmetric critic already sees (:data:`~sonarfollow.agents.asymmetric.PRIVILEGED`:
the true gap, bearing, the leader's relative pose and velocity). It cannot run on the Uno (the
export refuses it: it takes more inputs than the robot has); it bounds what the same PPO, the
same network and the same worlds reach when the leader's whereabouts are known, so the gap
between it and the robot's policy is what the sensors cost — the teacher–student technique of
sim-to-real locomotion training (Lee et al. 2020, "Learning quadrupedal locomotion over
challenging terrain"; Chen et al. 2019, "Learning by cheating").

Per seed, from one initial policy (default: the shipped one):

* **teacher**: the initial policy with its first layer widened to the privileged inputs (their
  weights zero, so it starts acting exactly as the initial policy), fine-tuned by PPO;
* **control**: the initial policy fine-tuned by the same PPO for the same steps on the robot's
  inputs only — what the fine-tuning alone buys;
* **student**: the initial policy fitted by DAgger to the teacher's actions on the robot's inputs
  (the student drives, the teacher labels) — what of the teacher the robot's inputs can carry.

Then :func:`sonarfollow.agents.compare.compare` evaluates the initial policy and the three on
the validation seeds, nominal and randomised. Everything is seeded from the seed."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sonarfollow.agents.asymmetric import PRIVILEGED, AsymmetricActorCriticPolicy, privileged
from sonarfollow.agents.train import behaviour_clone, load_configs, ppo_kwargs
from sonarfollow.config import deep_merge
from sonarfollow.envs.config import ConfigError
from sonarfollow.export.actor import ModelError, actor_from_sb3_policy, load_model, resolve_model
from sonarfollow.jsonio import write_json

DAGGER_SEED_BASE = 600_000
"""Episode seeds of the DAgger rollouts (training seeds: below every validation and suite block)."""


def _load_init(init: str | Path | None):
    path = resolve_model(init)
    model = load_model(path)
    pol = model.policy
    if not isinstance(pol, AsymmetricActorCriticPolicy):
        raise ModelError(f"{path}: the teacher starts from an asymmetric actor-critic policy (policy.asymmetric: "
                         f"true), whose critic already reads the privileged inputs; this one is {type(pol).__name__}")
    return path, model


def widen(init_policy, policy) -> None:
    """Copy ``init_policy``'s weights into ``policy``, whose actor may read more inputs: the extra
    columns of its first layer are zero, so it acts exactly as ``init_policy`` on any input."""
    import torch

    src, dst = init_policy.state_dict(), policy.state_dict()
    if src.keys() != dst.keys():
        raise ModelError("the initial policy's layers differ from the teacher's (actor and critic sizes must match)")
    for k, v in src.items():
        if dst[k].shape == v.shape:
            continue
        if v.dim() != 2 or dst[k].shape[0] != v.shape[0] or dst[k].shape[1] < v.shape[1]:
            raise ModelError(f"{k}: {tuple(v.shape)} cannot be widened to {tuple(dst[k].shape)}")
        wide = torch.zeros_like(dst[k])
        wide[:, : v.shape[1]] = v
        src[k] = wide
    policy.load_state_dict(src)


def fine_tune(init: str | Path | None, seed: int, steps: int, out: str | Path, privileged_actor: bool,
              config: str | Path | None = None, overrides: dict | None = None):
    """PPO from ``init`` for ``steps`` in the training world of ``config`` (its mix, no ramp: the
    initial policy knows the task), the actor reading the privileged inputs or not. Saves ``out``.
    ``overrides``: over the training config, as for ``train``."""
    import torch
    from stable_baselines3 import PPO

    from sonarfollow.agents.vec_env import make_batched
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    _, base = _load_init(init)
    cfg, env_cfg = load_configs(config, deep_merge(overrides or {}, {"seed": seed}))
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    venv = make_batched(cfg.n_envs, config=env_cfg, privileged=True)
    venv.env_method("set_nominal_prob", env_cfg.randomization.nominal_prob)
    n_obs = SonarFollowEnv(env_cfg).observation_space.shape[0]
    kw = {"net_arch": {"pi": list(cfg.policy.actor), "vf": list(cfg.policy.critic)}, "activation_fn": torch.nn.ReLU,
          "log_std_init": cfg.policy.log_std_init,
          "n_actor_inputs": n_obs + len(PRIVILEGED) if privileged_actor else n_obs}
    try:
        model = PPO(AsymmetricActorCriticPolicy, venv, seed=seed, device="cpu", verbose=0, policy_kwargs=kw,
                    **ppo_kwargs(cfg.ppo))
        widen(base.policy, model.policy)
        venv.seed(seed * 1000 + 500)  # after PPO(), which seeds the envs with its own seed (train.py)
        model.learn(steps)
    finally:
        venv.close()
    _save(model, Path(out))
    return model


def distill(teacher: str | Path, init: str | Path | None, seed: int, rounds: int, episodes: int,
            out: str | Path, config: str | Path | None = None, overrides: dict | None = None) -> list[float]:
    """DAgger: the teacher drives round 0, the student every later one; the teacher labels every
    state; after each round the student's actor (from ``init``) is fitted to all labels so far
    (``behaviour_cloning``'s epochs and rate). Saves ``out``; returns each round's fit loss."""
    import torch

    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    cfg, env_cfg = load_configs(config, deep_merge(overrides or {}, {"seed": seed}))
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    tm = load_model(resolve_model(teacher))
    n_t = getattr(tm.policy, "n_actor_inputs", None)
    env = SonarFollowEnv(env_cfg)
    n_obs = env.observation_space.shape[0]
    if n_t != n_obs + len(PRIVILEGED):
        raise ModelError(f"{teacher} is not a privileged teacher of this env config (its actor takes {n_t} inputs; "
                         f"a teacher takes the {n_obs} observation values and {len(PRIVILEGED)} privileged ones)")
    label_of = actor_from_sb3_policy(tm.policy)
    _, model = _load_init(init)
    duration, names = env_cfg.episode.duration_s, env_cfg.episode.scenarios
    xs, ys, losses = [], [], []
    for r in range(rounds + 1):
        student = actor_from_sb3_policy(model.policy)
        for k in range(episodes):
            obs, info = env.reset(seed=DAGGER_SEED_BASE + 1000 * seed + 100 * r + k,
                                  options={"scenario": names[k % len(names)]})
            done = False
            while not done:
                label = label_of.act(np.concatenate([obs, privileged(info, duration)]).astype(np.float32))
                xs.append(obs)
                ys.append(label)
                obs, _, term, trunc, info = env.step(label if r == 0 else student.act(obs))
                done = term or trunc
        losses.append(behaviour_clone(model, np.asarray(xs, np.float32), np.asarray(ys, np.float32),
                                      cfg.behaviour_cloning, seed + r))
    _save(model, Path(out))
    return losses


def _save(model, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".partial.zip")  # a killed save leaves no model under the final name
    model.save(tmp)
    tmp.replace(out)


def run(init: str | Path | None, seeds: list[int], steps: int, rounds: int, episodes: int, out_dir: str | Path,
        eval_seeds: int = 20, config: str | Path | None = None, workers: int | None = None) -> dict:
    """Teacher, control and student for every seed, then all of them (and ``init``) on the
    validation seeds; writes ``out_dir/compare.md`` and ``compare.json``."""
    from sonarfollow.agents.compare import compare, table

    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"teacher: seeds must be distinct, got {seeds!r}")
    if steps < 1 or rounds < 0 or episodes < 1:
        raise ConfigError(f"teacher: steps >= 1, rounds >= 0 and episodes >= 1, got {steps}, {rounds}, {episodes}")
    init_path, _ = _load_init(init)  # refused before any work
    out_dir = Path(out_dir)
    groups: dict[str, list[Path]] = {"initial": [init_path], "teacher": [], "control": [], "student": []}
    for seed in seeds:
        d = out_dir / f"seed{seed}"
        meta = {"init": str(init_path), "seed": seed, "steps": steps, "dagger_rounds": rounds,
                "dagger_episodes": episodes}
        for name, priv in (("teacher", True), ("control", False)):
            t0 = time.time()
            fine_tune(init_path, seed, steps, d / f"{name}.zip", priv, config)
            meta[f"{name}_seconds"] = round(time.time() - t0, 1)
            print(f"seed {seed}: {name} fine-tuned in {meta[f'{name}_seconds']:.0f} s")
        t0 = time.time()
        meta["dagger_loss"] = distill(d / "teacher.zip", init_path, seed, rounds, episodes, d / "student.zip", config)
        meta["student_seconds"] = round(time.time() - t0, 1)
        print(f"seed {seed}: student distilled in {meta['student_seconds']:.0f} s "
              f"(final fit MSE {meta['dagger_loss'][-1]:.4f})")
        write_json(d / "meta.json", meta)
        for name in ("teacher", "control", "student"):
            groups[name].append(d / f"{name}.zip")
    results = compare(groups, eval_seeds, workers)
    text = (f"# Privileged teacher, control and student from {init_path}\n\n{steps} PPO steps per fine-tune, "
            f"{rounds} DAgger rounds of {episodes} episodes, seeds {seeds}; validation seeds ({eval_seeds} per "
            f"scenario and world), mean (min–max) over the seeds.\n\n{table(results)}\n")
    (out_dir / "compare.md").write_text(text)
    write_json(out_dir / "compare.json", results)
    print(text)
    return results
