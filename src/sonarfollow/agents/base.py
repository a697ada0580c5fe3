"""What every controller offers the evaluation suite: observation in, action out."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Agent(Protocol):
    name: str

    def reset(self) -> None:
        """Forget internal state at the start of an episode."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action (left, right duty in [−1, 1]) for one observation.

        An agent may also define ``observe(info)``, called with the env's info before each
        ``act`` (the firmware agent takes the raw echo widths from it)."""
