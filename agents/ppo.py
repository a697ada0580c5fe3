"""Trained PPO policies as agents (their float actor)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sonarfollow.export.actor import ActorMLP, load_actor, resolve_model


class PolicyAgent:
    """The float actor of a trained policy: deterministic (the Gaussian's mean), clipped."""

    def __init__(self, actor: ActorMLP, name: str = "ppo"):
        self.actor = actor
        self.name = name

    @classmethod
    def load(cls, spec: str | Path | None = None, perturb: tuple[float, int] | None = None, **_) -> "PolicyAgent":
        """``perturb`` (relative size, seed): the actor :meth:`~ActorMLP.perturbed` so."""
        path = resolve_model(spec)
        actor = load_actor(path)
        if perturb is not None:
            actor = actor.perturbed(*perturb)
        return cls(actor, name=f"ppo:{path}" + (f" perturbed {perturb[0]:g} seed {perturb[1]}" if perturb else ""))

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actor.act(obs)
