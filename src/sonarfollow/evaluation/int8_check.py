"""``sonarfollow int8-check``: is the int8 policy as good as the float one, measured against the
closed loop's own sensitivity?

The suite's figures are those of a chaotic closed loop: any change to a policy, however small,
moves trajectories, and with them whether a leader crossing far ahead is met or missed. So
"int8 within x % of float" only means something next to what a change that is *not*
quantisation does. This check runs, on validation seeds apart from everything else
(:data:`~sonarfollow.evaluation.evaluate.FLOOR_SEED_BASE`), in the nominal world and in seeded
randomised worlds:

* the float policy;
* its int8 model, quantised as the export does (the integer reference; the firmware computes
  the same integers);
* ``perturbations`` copies of the float policy with every weight and bias scaled by
  ``1 + 10⁻³·N(0, 1)`` (:meth:`~sonarfollow.export.actor.ActorMLP.perturbed`): on a row's largest
  weight about a tenth of one int8 step, on its smaller weights less.

A metric's **floor** is three times the root-mean-square change of it among the perturbed copies
(and, for the episode rates — collisions, lost —, at least one episode): int8 fails a metric when
it is *worse* than float by more than that (better is no failure). Three times the RMS of six
copies: a change of the copies' own kind fails a given metric about once in a hundred
(Student's t, 6 degrees of freedom); the largest of four copies, the first rule tried, would
have failed one of the eight metrics in about half the checks. Measured on the five default-budget
seeds (README, "How good int8 is"; then on the in-beam RMS): the perturbed copies moved the RMS gap
error by up to 17 %, the time in band by up to 2.7 points. ``sonarfollow fidelity`` (``evaluation/fidelity.py``)
is the bar in a statistical form: paired, on 900 episodes per world.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sonarfollow.evaluation.evaluate import FLOOR_SEED_BASE, check_seeds
from sonarfollow.evaluation.score import WORLD_METRICS, WORLDS, score_worlds
from sonarfollow.envs.config import ConfigError, load_env_config
from sonarfollow.envs.robustness import nominal_config
from sonarfollow.common.jsonio import check_output_file, write_json

PERTURBATION = 1e-3
"""Relative size of the float policy's perturbations."""
FLOOR_SIGMAS = 3.0
CHECKED = {"track_err_median_m": (1, "relative"), "left_behind_rate": (1, "episodes"), "in_band": (-1, "points"),
           "collision_rate": (1, "episodes"), "lost_rate": (1, "episodes")}
"""Metric → (the sign of a change for the worse, how a change is measured: relative to float, in
points, or in points with one episode the least floor): ``score_worlds``' metrics."""
assert tuple(CHECKED) == WORLD_METRICS


def change(metric: str, value: float, reference: float) -> float:
    """``value`` against ``reference``: relative (tracking error: 0.05 = 5 % more) or in points
    (rates); NaN when either is undefined."""
    if not (math.isfinite(value) and math.isfinite(reference)):
        return math.nan
    if CHECKED[metric][1] == "relative":
        return value / reference - 1.0 if reference > 0 else float(value > 0)
    return value - reference


def _defined(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def verdict(summaries: dict[str, dict[str, float]]) -> dict[str, dict]:
    """Per checked metric: float, int8, int8's change, the perturbed copies' changes, the floor
    and whether int8 passes. ``summaries``: ``float``, ``int8`` and one or more ``perturbed …``
    entries, each a summary of the checked metrics with its ``episodes``."""
    base = summaries["float"]
    perturbed = [s for name, s in summaries.items() if name.startswith("perturbed")]
    if not perturbed:
        raise ValueError("int8-check: no perturbed float policy to measure the floor with")
    out = {}
    for m, (worse, unit) in CHECKED.items():
        d8 = change(m, summaries["int8"][m], base[m])
        dp = np.array([change(m, s[m], base[m]) for s in perturbed], dtype=float)
        known = dp[np.isfinite(dp)]  # a copy whose metric is undefined measures no floor
        floor = FLOOR_SIGMAS * float(np.sqrt(np.mean(known ** 2))) if known.size else math.nan
        if unit == "episodes":
            floor = max(floor, 1.0 / base["episodes"])
        # undefined (None) when int8's change or the floor is: neither a pass nor a failure
        passes = bool(worse * d8 <= floor + 1e-12) if math.isfinite(d8) and math.isfinite(floor) else None
        out[m] = {"float": _defined(base[m]), "int8": _defined(summaries["int8"][m]), "int8_change": _defined(d8),
                  "perturbed_changes": [_defined(d) for d in dp], "floor": _defined(floor), "passes": passes}
    return out


def check(model: str | Path | None, perturbations: int = 6, seeds: int = 20, workers: int | None = None,
          env_config: str | None = None, qat: bool | str | None = None, progress: bool = True) -> dict:
    """{world: {metric: verdict}} for ``model`` (a run folder or .zip; None: the shipped
    policy), each world on ``seeds`` validation seeds per scenario: the env config's world with its
    randomisation off, and fully randomised."""
    from sonarfollow.export.actor import fold_normalisation, load_actor, resolve_model
    from sonarfollow.export.export import quantize_model

    if isinstance(perturbations, bool) or not isinstance(perturbations, int) or not 1 <= perturbations <= 20:
        raise ConfigError(f"int8-check: perturbations must be an integer in 1..20, got {perturbations!r}")
    check_seeds("int8-check", seeds)
    env_cfg = nominal_config(load_env_config(env_config))
    path = resolve_model(model)
    q = quantize_model(fold_normalisation(load_actor(path)), env_cfg, path, qat)[0]  # once, for both worlds
    agents = {"float": (str(path), {}), "int8": (f"int8:{path}", {"quant_model": q})}
    agents |= {f"perturbed {k}": (str(path), {"perturb": (PERTURBATION, k)}) for k in range(1, perturbations + 1)}
    runs = {name: score_worlds(spec, env_cfg, seeds, FLOOR_SEED_BASE, workers, progress, name, agent_kw=kw)
            for name, (spec, kw) in agents.items()}
    episodes = seeds * len(env_cfg.episode.scenarios)
    return {world: verdict({name: {**r[world], "episodes": episodes} for name, r in runs.items()}) for world in WORLDS}


def _cell(metric: str, v: float | None) -> str:
    if v is None:
        return "—"
    return f"{v:.3f} m" if metric == "track_err_median_m" else f"{100 * v:.1f} %"


def _delta(metric: str, d: float | None) -> str:
    if d is None:
        return "—"
    return f"{100 * d:+.1f} %" if CHECKED[metric][1] == "relative" else f"{100 * d:+.1f} pt"


def table(results: dict) -> str:
    lines = ["| world | metric | float | int8 | int8 − float | perturbed float − float | floor | int8 |",
             "|---|---|---|---|---|---|---|---|"]
    for world, metrics in results.items():
        for m, v in metrics.items():
            dp = ", ".join(_delta(m, d) for d in v["perturbed_changes"])
            lines.append(f"| {world} | {m} | {_cell(m, v['float'])} | {_cell(m, v['int8'])} | "
                         f"{_delta(m, v['int8_change'])} | {dp} | {_delta(m, v['floor']).lstrip('+')} | "
                         f"{({True: 'ok', False: '**worse**', None: 'undefined'})[v['passes']]} |")
    return "\n".join(lines)


def main(model: str | None, perturbations: int, seeds: int, workers: int | None, out: str | None,
         env_config: str | None = None, qat: str | None = None) -> int:
    """Print the table (and write the JSON to ``out``, with what was checked); exit status 1 when
    int8 is worse than float beyond the floor on any metric in any world (a metric undefined for
    float or int8, an RMS with the leader never in the beam, is neither)."""
    if out:
        check_output_file(out)  # before the work, not after it
    results = check(model, perturbations, seeds, workers, env_config, qat)
    print(table(results))
    failed = [f"{w} {m}" for w, ms in results.items() for m, v in ms.items() if v["passes"] is False]
    print("int8 is within the floor everywhere" if not failed else f"int8 is worse than the floor: {', '.join(failed)}")
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        from sonarfollow.export.actor import resolve_model

        meta = {"model": str(resolve_model(model)), "seeds_per_scenario": seeds, "seed_base": FLOOR_SEED_BASE,
                "perturbations": perturbations, "perturbation": PERTURBATION, "env_config": env_config, "qat": qat}
        write_json(out, {"checked": meta, **results})
    return 1 if failed else 0
