"""Trained PPO policies as agents (their float actor)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sonarfollow.export.actor import ActorMLP, load_actor, resolve_model


class PolicyAgent:
    """The float actor of a trained policy: deterministic (the Gaussian's mean), clipped."""

    extra_inputs = 0
    """Actor inputs beyond the robot's observation (a privileged teacher's, below)."""

    def __init__(self, actor: ActorMLP, name: str = "ppo"):
        self.actor = actor
        self.name = name

    @classmethod
    def load(cls, spec: str | Path | None = None, perturb: tuple[float, int] | None = None, env_cfg=None,
             **_) -> "PolicyAgent":
        """``perturb`` (relative size, seed): the actor :meth:`~ActorMLP.perturbed` so. With
        ``env_cfg``, an actor that reads the privileged inputs after that config's observation
        (``sonarfollow teacher``) becomes a :class:`PrivilegedPolicyAgent`."""
        path = resolve_model(spec)
        actor = load_actor(path)
        if perturb is not None:
            actor = actor.perturbed(*perturb)
        name = f"ppo:{path}" + (f" perturbed {perturb[0]:g} seed {perturb[1]}" if perturb else "")
        if env_cfg is not None:
            from sonarfollow.agents.asymmetric import PRIVILEGED
            from sonarfollow.contract import ObservationSpec

            if actor.sizes[0] == ObservationSpec.from_env(env_cfg).n + len(PRIVILEGED):
                return PrivilegedPolicyAgent(actor, env_cfg.episode.duration_s, name="teacher" + name[3:])
        return cls(actor, name=name)

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actor.act(obs)


class PrivilegedPolicyAgent(PolicyAgent):
    """A privileged teacher's actor: the observation followed by the simulator's truth from
    ``info`` (what the asymmetric critic sees; its ``time_left`` scaled by ``duration_s``, the
    episode length it trained with). A bound for the report, not a robot's controller."""

    def __init__(self, actor: ActorMLP, duration_s: float, name: str = "teacher"):
        from sonarfollow.agents.asymmetric import PRIVILEGED, privileged

        super().__init__(actor, name)
        self.extra_inputs = len(PRIVILEGED)
        self._privileged = privileged  # bound once: act runs every control period
        self._duration = duration_s
        self._info: dict | None = None

    def reset(self) -> None:
        self._info = None

    def observe(self, info: dict) -> None:
        self._info = info

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self._info is None:
            raise RuntimeError("a privileged policy needs observe(info) before act() (run it through the evaluation suite)")
        return self.actor.act(np.concatenate([obs, self._privileged(self._info, self._duration)]).astype(np.float32))
