"""Trained PPO policies as agents, and where models are found."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sonarfollow.agents.actor import ActorMLP, ModelError, load_actor

POLICY_DIR = Path(__file__).resolve().parent / "policies"
DEFAULT_MODEL = POLICY_DIR / "default" / "policy.zip"


def resolve_model(spec: str | Path | None) -> Path:
    """``None``/``"default"``: the shipped policy; a run folder: its best model; else the file."""
    if spec is None or str(spec) == "default":
        path = DEFAULT_MODEL
    else:
        path = Path(spec)
        if path.is_dir():
            for name in ("best_model.zip", "final_model.zip", "policy.zip"):
                if (path / name).is_file():
                    return path / name
            raise ModelError(f"no best_model.zip, final_model.zip or policy.zip in {path}")
    if not path.is_file():
        raise ModelError(f"model not found: {path}")
    return path


class PolicyAgent:
    """The float actor of a trained policy: deterministic (the Gaussian's mean), clipped."""

    def __init__(self, actor: ActorMLP, name: str = "ppo"):
        self.actor = actor
        self.name = name

    @classmethod
    def load(cls, spec: str | Path | None = None, **_) -> "PolicyAgent":
        path = resolve_model(spec)
        return cls(load_actor(path), name=f"ppo:{path}")

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actor.act(obs)
