"""Two agents on the same seeds, compared episode by episode (evaluation v2).

Two agents run on the same (scenario, seed) pairs meet the same leader path and the same sensor
noise, so their difference is measured far more precisely than two separate summaries tell:

* ``track_err_ratio`` — median per-episode tracking error of A over B's, with the 95 % paired
  bootstrap interval (``scipy.stats.bootstrap``, ``paired=True``: the episodes resampled as pairs);
* ``<outcome>_diff`` for left behind, echo lost and collision — the difference of the rates
  (A − B) with its paired bootstrap interval, and ``<outcome>_mcnemar``: the exact McNemar test
  on the discordant pairs (``scipy.stats.binomtest``: of the episodes where one agent failed and
  the other did not, is A's share different from half?), with the counts behind it.

The ratio is of medians over every paired episode (pooled, not per scenario: the pairs are the
unit resampled).

:func:`fidelity` turns that into the verdict of the int8 and firmware fidelity bar: on at least
``FIDELITY_EPISODES`` paired episodes per world, the interval of the tracking-error ratio lies
within ``FIDELITY_RATIO`` and no outcome is worse by McNemar at ``ALPHA``.
"""

from __future__ import annotations

import math

import numpy as np

from sonarfollow.evaluation.evaluate import BOOTSTRAP_RESAMPLES, Episode, interval

OUTCOMES = ("left_behind", "lost", "collision")
"""The per-episode failures compared (``Episode`` fields)."""
OUTCOME_NAMES = {"left_behind": "left behind", "lost": "echo lost", "collision": "collision"}
ALPHA = 0.05
FIDELITY_RATIO = (0.95, 1.05)
"""The interval of the tracking-error ratio (int8 or firmware over float) must lie within this."""
FIDELITY_EPISODES = 900
"""Paired episodes per world the fidelity bar is decided on (100 seeds × 9 scenarios)."""


class PairingError(ValueError):
    """The two sets of episodes do not run on the same (scenario, seed) pairs."""


def pair(a: list[Episode], b: list[Episode]) -> tuple[list[Episode], list[Episode]]:
    """``a`` and ``b`` in the same (scenario, seed) order; refused unless they hold the same pairs."""
    ka = {(e.scenario, e.seed): e for e in a}
    kb = {(e.scenario, e.seed): e for e in b}
    if len(ka) != len(a) or len(kb) != len(b):
        raise PairingError("an episode (scenario, seed) appears twice")
    if ka.keys() != kb.keys():
        only = sorted(ka.keys() ^ kb.keys())[:3]
        raise PairingError(f"the agents ran on different episodes (e.g. {only}): a paired comparison needs the same seeds")
    keys = sorted(ka)
    return [ka[k] for k in keys], [kb[k] for k in keys]


def _interval(data: tuple[np.ndarray, ...], statistic, seed: int, resamples: int) -> tuple[float, float]:
    """The 95 % paired bootstrap interval of ``statistic`` (``scipy.stats.bootstrap``, the pairs
    resampled together), read by order statistics of its bootstrap distribution as the summaries'
    intervals are (``evaluation/evaluate.py``)."""
    from scipy.stats import bootstrap

    if len(data[0]) < 2:
        return (math.nan, math.nan)
    res = bootstrap(data, statistic, paired=True, vectorized=True, n_resamples=resamples, method="percentile",
                    rng=np.random.default_rng(seed))
    return interval(res.bootstrap_distribution)


def _median_ratio(x, y, axis=-1):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.median(x, axis=axis) / np.median(y, axis=axis)


def _mean_diff(x, y, axis=-1):
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


def mcnemar_p(a_only: int, b_only: int) -> float:
    """The exact two-sided McNemar p of ``a_only`` against ``b_only`` discordant pairs: the
    binomial test of ``a_only`` out of them under a fair coin (1 when there are none)."""
    from scipy.stats import binomtest

    n = a_only + b_only
    return float(binomtest(a_only, n, 0.5).pvalue) if n else 1.0


def mcnemar(a: np.ndarray, b: np.ndarray) -> dict:
    """The exact McNemar test of two paired binary outcomes: ``a_only`` episodes where only A
    failed, ``b_only`` where only B did, and :func:`mcnemar_p`."""
    a_only, b_only = int(np.sum(a & ~b)), int(np.sum(~a & b))
    return {"a_only": a_only, "b_only": b_only, "p": mcnemar_p(a_only, b_only)}


def paired(a: list[Episode], b: list[Episode], resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> dict:
    """A against B on the same episodes: the tracking-error ratio and the outcome differences
    with their paired intervals, and McNemar on each outcome."""
    a, b = pair(a, b)
    ta = np.array([e.track_err_m for e in a])
    tb = np.array([e.track_err_m for e in b])
    out: dict = {"episodes": len(a), "track_err_median_a_m": float(np.median(ta)),
                 "track_err_median_b_m": float(np.median(tb)),
                 "track_err_ratio": float(_median_ratio(ta, tb)),
                 "track_err_ratio_ci": _interval((ta, tb), _median_ratio, seed, resamples)}
    for k in OUTCOMES:
        fa = np.array([bool(getattr(e, k)) for e in a])
        fb = np.array([bool(getattr(e, k)) for e in b])
        out[f"{k}_rate_a"], out[f"{k}_rate_b"] = float(fa.mean()), float(fb.mean())
        out[f"{k}_diff"] = float(fa.mean() - fb.mean())
        out[f"{k}_diff_ci"] = ((0.0, 0.0) if not (fa ^ fb).any()  # identical outcomes: no spread to resample
                               else _interval((fa.astype(float), fb.astype(float)), _mean_diff, seed, resamples))
        out[f"{k}_mcnemar"] = mcnemar(fa, fb)
    return out


def paired_table(rows: dict[str, dict]) -> str:
    """One row per comparison (``"A vs B"`` → :func:`paired`'s result)."""
    head = ("| A vs B | episodes | track err p50 A / B [m] | ratio A/B [95 %] | "
            + " | ".join(f"{OUTCOME_NAMES[k]} A − B [95 %] (only A / only B, McNemar p)" for k in OUTCOMES) + " |")
    lines = [head, "|---|---|---|---|" + "---|" * len(OUTCOMES)]
    for name, r in rows.items():
        lo, hi = r["track_err_ratio_ci"]
        cells = [f"{r['episodes']}", f"{r['track_err_median_a_m']:.3f} / {r['track_err_median_b_m']:.3f}",
                 f"{r['track_err_ratio']:.3f} [{lo:.3f}, {hi:.3f}]"]
        for k in OUTCOMES:
            d, (dl, dh), m = r[f"{k}_diff"], r[f"{k}_diff_ci"], r[f"{k}_mcnemar"]
            cells.append(f"{100 * d:+.1f} [{100 * dl:+.1f}, {100 * dh:+.1f}] pts ({m['a_only']} / {m['b_only']}, "
                         f"p {m['p']:.3f})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fidelity(result: dict, min_episodes: int = FIDELITY_EPISODES) -> dict:
    """The fidelity verdict of a :func:`paired` result (A: int8 or firmware, B: float): PASS
    when it has ``min_episodes`` pairs, the ratio's interval lies within ``FIDELITY_RATIO`` and
    no outcome of A is worse than B's at McNemar p < ``ALPHA``; else what fails, by how much."""
    fails = []
    if result["episodes"] < min_episodes:
        fails.append(f"{result['episodes']} paired episodes, the bar needs {min_episodes}")
    lo, hi = result["track_err_ratio_ci"]
    if not (FIDELITY_RATIO[0] <= lo and hi <= FIDELITY_RATIO[1]):
        fails.append(f"tracking-error ratio interval [{lo:.3f}, {hi:.3f}] not within "
                     f"[{FIDELITY_RATIO[0]}, {FIDELITY_RATIO[1]}]")
    for k in OUTCOMES:
        m = result[f"{k}_mcnemar"]
        if m["a_only"] > m["b_only"] and m["p"] < ALPHA:
            fails.append(f"{OUTCOME_NAMES[k]} worse: {m['a_only']} episodes against {m['b_only']} (McNemar p {m['p']:.3g})")
    return {"passes": not fails, "fails": fails}
