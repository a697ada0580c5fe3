"""Choose each hidden unit's activation clip point for the integer arithmetic, not only for its
range.

The requantisation is a shift, so a unit's weight step is a power of two times its activation
step (``quantize``): where a unit's clip point falls between two powers of two decides how its
weights round, and its scale folds into the next layer's columns too. A clip point from
calibration alone is therefore one arbitrary point of a sawtooth. This search tries, unit by
unit, a few clip points at and above the calibrated one (gains in [1, 2): one octave covers
every rounding grid) and keeps a gain when the int8 actor's output, computed by the exact
integer reference, moves closer to the float actor's on the calibration observations (mean
squared duty error). Coordinate descent over a deterministic subsample, no training.
"""

from __future__ import annotations

import numpy as np

from sonarfollow.contract import PWM_MAX, ObservationSpec
from sonarfollow.export.actor import ActorMLP
from sonarfollow.export.quantize import calibrate, forward_int, quantize

GAINS = (1.0, 2 ** 0.25, 2 ** 0.5, 2 ** 0.75)
"""Candidate clip-point gains: four per octave."""
MAX_ROWS = 3000
"""Calibration observations the search scores on (an evenly spaced subsample beyond that)."""


def search_clip_points(actor: ActorMLP, spec: ObservationSpec, calib_obs: np.ndarray, sweeps: int = 2,
                       gains: tuple[float, ...] = GAINS, percentile: float = 100.0,
                       report: dict | None = None, target: np.ndarray | None = None) -> list[np.ndarray]:
    """Per hidden unit the clip point (calibrated point x a gain of ``gains``) that minimises
    the mean squared duty error on ``calib_obs``: against the actor's own duty, or ``target``
    (N, 2; e.g. the trained policy's, when ``actor`` is its fine-tuned copy). ``report`` (a dict)
    receives the error before and after."""
    obs = np.asarray(calib_obs)
    base = calibrate(actor, obs, percentile)
    if target is not None and np.shape(target) != (len(obs), 2):
        raise ValueError(f"target: one duty pair per calibration observation, got shape {np.shape(target)}")
    rows = np.linspace(0, len(obs) - 1, MAX_ROWS).astype(int) if len(obs) > MAX_ROWS else np.arange(len(obs))
    obs = obs[rows]
    ints = spec.ints_from_obs(obs)
    target = np.clip(actor.forward(obs) if target is None else np.asarray(target)[rows], -1.0, 1.0)
    g = [np.ones(len(m)) for m in base]

    def loss() -> float:
        q = quantize(actor, spec, obs[:1], n_golden=1, act_max=[m * k for m, k in zip(base, g)])
        return float(np.mean((forward_int(q, ints) / PWM_MAX - target) ** 2))

    before = best = loss()
    for _ in range(sweeps):
        improved = False
        for layer in range(len(g)):
            for unit in range(len(g[layer])):
                keep = g[layer][unit]
                for cand in gains:
                    if cand == keep:
                        continue
                    g[layer][unit] = cand
                    val = loss()
                    if val < best - 1e-12:
                        best, keep, improved = val, cand, True
                g[layer][unit] = keep
        if not improved:
            break
    if report is not None:
        report.update(mse_before=before, mse_after=best, gains=[k.tolist() for k in g])
    return [m * k for m, k in zip(base, g)]
