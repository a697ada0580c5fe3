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

Then :func:`sonarfollow.evaluation.compare.compare` evaluates the initial policy and the three on
the validation seeds, nominal and randomised. Everything is seeded from the seed."""

from __future__ import annotations

import time
from pathlib import Path

from sonarfollow.agents.asymmetric import PRIVILEGED, AsymmetricActorCriticPolicy
from sonarfollow.training.train import _atomic_save, behaviour_clone, collect_labelled, load_configs, ppo_kwargs
from sonarfollow.common.config import deep_merge
from sonarfollow.envs.config import ConfigError
from sonarfollow.export.actor import ModelError, actor_from_sb3_policy, load_model, resolve_model
from sonarfollow.common.jsonio import check_output_dir, write_json

FINE_TUNE_SEED_BASE = 4_000_000
"""The fine-tunes' env seeds: env ``i`` of seed ``s`` starts from ``+ 1000·s + i`` (training seeds,
apart from every validation and suite block: tests/agents/test_seed_blocks.py)."""
DAGGER_SEED_BASE = 5_000_000
"""The DAgger rollouts' episode seeds: ``+ 10,000·s + 100·round + k``."""
MAX_ROUNDS, MAX_EPISODES = 20, 100  # so that no two rounds or seeds share a DAgger episode


def _load_init(init: str | Path | None, n_obs: int | None = None):
    """The initial policy: an asymmetric actor-critic whose actor reads ``n_obs`` values."""
    path = resolve_model(init)
    model = load_model(path)
    pol = model.policy
    if not isinstance(pol, AsymmetricActorCriticPolicy):
        raise ModelError(f"{path}: the teacher starts from an asymmetric actor-critic policy (policy.asymmetric: "
                         f"true), whose critic already reads the privileged inputs; this one is {type(pol).__name__}")
    if n_obs is not None and (pol.n_actor_inputs != n_obs or pol.features_dim != n_obs + len(PRIVILEGED)):
        raise ModelError(f"{path}: its actor reads {pol.n_actor_inputs} values and its critic {pol.features_dim}; "
                         f"this env config's observation has {n_obs} (and {len(PRIVILEGED)} privileged values)")
    return path, model


def widen(init_policy, policy) -> None:
    """Copy ``init_policy``'s weights into ``policy``, whose actor also reads the privileged
    inputs: the first layer's columns for those are zero, so it acts exactly as ``init_policy``."""
    import torch

    key = "mlp_extractor.policy_net.0.weight"
    src, dst = init_policy.state_dict(), policy.state_dict()
    if src.keys() != dst.keys() or any(src[k].shape != dst[k].shape for k in src if k != key):
        raise ModelError("the initial policy's layers differ from the teacher's (actor and critic sizes must match)")
    n_in, n_wide = src[key].shape[1], dst[key].shape[1]
    if n_wide != n_in + len(PRIVILEGED) or n_in != init_policy.n_actor_inputs:
        raise ModelError(f"{key}: {tuple(src[key].shape)} cannot be widened to {tuple(dst[key].shape)} "
                         f"(the robot's inputs followed by the {len(PRIVILEGED)} privileged ones)")
    wide = torch.zeros_like(dst[key])
    wide[:, :n_in] = src[key]
    policy.load_state_dict({**src, key: wide})


def _configs(config, overrides, seed):
    return load_configs(config, deep_merge(overrides or {}, {"seed": seed}))


def fine_tune(init: str | Path | None, seed: int, steps: int, out: str | Path, privileged_actor: bool,
              config: str | Path | None = None, overrides: dict | None = None):
    """PPO from ``init`` for ``steps`` in the training world of ``config`` (its mix, no ramp: the
    initial policy knows the task), the actor reading the privileged inputs or not. Saves ``out``.
    ``overrides``: over the training config, as for ``train``."""
    import torch
    from stable_baselines3 import PPO

    from sonarfollow.training.vec_env import make_batched
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    cfg, env_cfg = _configs(config, overrides, seed)
    n_obs = SonarFollowEnv(env_cfg).observation_space.shape[0]
    _, base = _load_init(init, n_obs)
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    venv = make_batched(cfg.n_envs, config=env_cfg, privileged=True)  # the config's mix, no ramp
    bp = base.policy
    kw = {"net_arch": bp.net_arch, "activation_fn": bp.activation_fn, "log_std_init": cfg.policy.log_std_init,
          "n_actor_inputs": n_obs + len(PRIVILEGED) if privileged_actor else n_obs}
    try:
        model = PPO(AsymmetricActorCriticPolicy, venv, seed=seed, device="cpu", verbose=0, policy_kwargs=kw,
                    **ppo_kwargs(cfg.ppo))
        if privileged_actor:
            widen(bp, model.policy)
        else:
            model.policy.load_state_dict(bp.state_dict())
        venv.seed(FINE_TUNE_SEED_BASE + 1000 * seed)  # after PPO(), which seeds the envs with its own seed
        model.learn(steps)
    finally:
        venv.close()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _atomic_save(model, out)
    return model


def distill(teacher: str | Path, init: str | Path | None, seed: int, rounds: int, episodes: int,
            out: str | Path, config: str | Path | None = None, overrides: dict | None = None) -> list[float]:
    """DAgger: the teacher drives round 0, the student every later one; the teacher labels every
    state; after each round the student's actor (from ``init``) is fitted to all labels so far
    (``behaviour_cloning``'s epochs and rate). Saves ``out``; returns each round's fit loss."""
    import numpy as np
    import torch

    from sonarfollow.agents.ppo import PolicyAgent, PrivilegedPolicyAgent
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    _check_budget(rounds, episodes)
    cfg, env_cfg = _configs(config, overrides, seed)
    n_obs = SonarFollowEnv(env_cfg).observation_space.shape[0]
    labeller = PolicyAgent.load(teacher, env_cfg=env_cfg)  # a teacher's actor gets the truth from the env's info
    if not isinstance(labeller, PrivilegedPolicyAgent):
        raise ModelError(f"{teacher} is not a privileged teacher of this env config (its actor takes "
                         f"{labeller.actor.sizes[0]} inputs; a teacher takes the {n_obs} observation values and "
                         f"{len(PRIVILEGED)} privileged ones)")
    _, model = _load_init(init, n_obs)
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    xs, ys, losses = [], [], []
    for r in range(rounds + 1):
        student = None if r == 0 else actor_from_sb3_policy(model.policy)
        x, y = collect_labelled(env_cfg, episodes, 10 * seed, student, r, labeller, DAGGER_SEED_BASE)
        xs.append(x)
        ys.append(y)
        losses.append(behaviour_clone(model, np.concatenate(xs), np.concatenate(ys), cfg.behaviour_cloning, seed + r))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _atomic_save(model, out)
    return losses


def _check_budget(rounds: int, episodes: int) -> None:
    if not (0 <= rounds <= MAX_ROUNDS and 1 <= episodes <= MAX_EPISODES):
        raise ConfigError(f"teacher: DAgger rounds must be in 0..{MAX_ROUNDS} and episodes per round in "
                          f"1..{MAX_EPISODES}, got {rounds} and {episodes}")


def run(init: str | Path | None, seeds: list[int], steps: int, rounds: int, episodes: int, out_dir: str | Path,
        eval_seeds: int = 20, config: str | Path | None = None, workers: int | None = None) -> dict:
    """Teacher, control and student for every seed, then all of them (and ``init``) on the
    validation seeds; writes ``out_dir/seed<S>/{teacher,control,student}.zip, meta.json`` and
    ``out_dir/compare.md``, ``compare.json``. Every input is checked before any work."""
    from sonarfollow.evaluation.compare import compare, table
    from sonarfollow.evaluation.evaluate import check_seeds
    from sonarfollow.envs.sonar_follow import SonarFollowEnv

    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"teacher: seeds must be distinct, got {seeds!r}")
    if steps < 1:
        raise ConfigError(f"teacher: steps must be at least 1, got {steps}")
    _check_budget(rounds, episodes)
    check_seeds("teacher", eval_seeds)
    envs = [_configs(config, None, s)[1] for s in seeds]  # every seed's config valid
    init_path, _ = _load_init(init, SonarFollowEnv(envs[0]).observation_space.shape[0])
    out_dir = check_output_dir(out_dir)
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
    write_json(out_dir / "compare.json", results)
    (out_dir / "compare.md").write_text(text)
    print(text)
    return results
