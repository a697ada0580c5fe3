"""Asymmetric actor-critic for PPO: the critic sees privileged simulator state, the actor only
the Uno's inputs — and only the actor is exported.

The env's observation stays what the robot has; :class:`PrivilegedObservation` (a training-time
wrapper) appends the ground truth from ``info`` to it, and :class:`AsymmetricActorCriticPolicy`
feeds the actor network the first ``n_actor_inputs`` values only. The actor's weights are then
an ordinary MLP over the robot's observation (``export.actor.actor_from_sb3_policy`` reads
them as for any policy). The technique is standard in sim-to-real training (asymmetric
actor-critic, Pinto et al. 2017): a value function that knows where the leader is gives the
policy a far less noisy advantage while the leader is out of the beam.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor
from torch import nn

PRIVILEGED = ("gap", "bearing", "lead_fwd", "lead_lat", "lead_cos", "lead_sin", "rel_vx", "rel_vy", "rel_w",
              "echo_l", "echo_r", "in_beam", "time_left")
"""The privileged inputs of the critic, each scaled to about [−1, 1]."""


def privileged(info: dict, duration_s: float) -> np.ndarray:
    fx, fy, fth = info["follower_pose"]
    lx, ly, lth = info["leader_pose"]
    lvx, lvy, lw = info["leader_velocity"]
    vx, vy, w = info["follower_velocity"]
    c, s = math.cos(fth), math.sin(fth)
    dx, dy = lx - fx, ly - fy
    dth = lth - fth
    return np.array([
        min(max(info["gap_m"], -0.5), 4.0) / 2.0,
        info["bearing_rad"] / math.pi,
        (c * dx + s * dy) / 4.0, (-s * dx + c * dy) / 4.0, math.cos(dth), math.sin(dth),
        (c * lvx + s * lvy - vx) / 0.7, (-s * lvx + c * lvy - vy) / 0.7, (lw - w) / 3.0,
        float(info["leader_echo"][0]), float(info["leader_echo"][1]), float(info["leader_in_beam"]),
        1.0 - info["t_s"] / duration_s,
    ], dtype=np.float32)


class PrivilegedObservation(gym.Wrapper):
    """Observation = the robot's inputs followed by :data:`PRIVILEGED` (training only)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.observation_space
        n = len(PRIVILEGED)
        self.n_actor_inputs = base.shape[0]
        self.observation_space = spaces.Box(np.concatenate([base.low, np.full(n, -4.0, np.float32)]),
                                            np.concatenate([base.high, np.full(n, 4.0, np.float32)]), dtype=np.float32)
        self._duration = env.unwrapped.cfg.episode.duration_s

    def _obs(self, obs, info):
        return np.concatenate([obs, privileged(info, self._duration)]).astype(np.float32)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return self._obs(obs, info), info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return self._obs(obs, info), r, term, trunc, info


class AsymmetricExtractor(nn.Module):
    """The actor's MLP over the first ``n_actor`` features, the critic's over all of them."""

    def __init__(self, n_actor: int, n_all: int, pi: list[int], vf: list[int], activation_fn, device):
        super().__init__()
        actor = MlpExtractor(n_actor, {"pi": list(pi), "vf": []}, activation_fn, device)
        critic = MlpExtractor(n_all, {"pi": [], "vf": list(vf)}, activation_fn, device)
        self.policy_net, self.value_net = actor.policy_net, critic.value_net
        self.latent_dim_pi, self.latent_dim_vf = actor.latent_dim_pi, critic.latent_dim_vf
        self.n_actor = n_actor

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features[..., : self.n_actor])

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


class AsymmetricActorCriticPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` with the actor restricted to the first ``n_actor_inputs`` values."""

    def __init__(self, *args, n_actor_inputs: int, **kwargs):
        self.n_actor_inputs = n_actor_inputs
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        arch = self.net_arch
        if not isinstance(arch, dict):
            raise ValueError("the asymmetric policy needs net_arch={'pi': [...], 'vf': [...]}")
        self.mlp_extractor = AsymmetricExtractor(self.n_actor_inputs, self.features_dim, arch.get("pi", []),
                                                 arch.get("vf", []), self.activation_fn, self.device)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data["n_actor_inputs"] = self.n_actor_inputs
        return data
