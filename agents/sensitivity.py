"""``sonarfollow sensitivity``: which uncertain parameter costs an agent what.

The robustness world draws every range of ``configs/env/randomized.yaml`` at once, so its table
says how much the agent loses but not to what. This runs the suite once per range: that range
drawn as in the randomised world, every other parameter at its configured value. An episode's
randomisation draws are always the same in number and order (:func:`~sonarfollow.envs.world.
draw_randomization`), so on a given seed a range takes the very value it takes in the fully
randomised world, and the scenario is the same: two rows differ by that one parameter
(common random numbers). The rows are

* ``none``: every range off (the configured world, on the same seeds): the reference;
* one row per range the randomised world spreads;
* ``all``: the whole randomised world.

Each row's change in lost rate against ``none`` comes with a 95 % interval from a paired bootstrap
over the episodes (the same (scenario, seed) in both rows). The seeds are validation seeds of the
command's own (:data:`~sonarfollow.agents.evaluate.SENSITIVITY_SEED_BASE`), apart from the
suites and from every choice the training makes: what it finds may guide training without
tuning anything to a suite.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sonarfollow.agents.evaluate import SENSITIVITY_SEED_BASE, run_suite, summarise
from sonarfollow.envs.config import ConfigError, EnvConfig, RandomizationConfig, load_env_config
from sonarfollow.envs.robustness import RANDOMIZED_ENV_CONFIG, robust_config
from sonarfollow.jsonio import write_json

MAX_SEEDS = 100
"""Seeds per scenario at most: the command's block (``SENSITIVITY_SEED_BASE`` + 0..99)."""
ROW_METRICS = ("rms_gap_m", "in_band", "collision_rate", "lost_rate", "echo_frac")
BOOTSTRAP = 2000


def off_ranges(cfg: EnvConfig) -> dict:
    """Every range at the value that leaves its parameter as ``cfg`` configures it."""
    out = {}
    for key, value in cfg.randomization.ranges.model_dump(mode="json").items():
        if key == "sonar_noise_std_m":
            out[key] = [cfg.sonar.noise_std_m] * 2
        elif key == "temperature_c":
            out[key] = [cfg.sonar.temperature_c] * 2
        elif isinstance(value, (list, type(None))):
            out[key] = None
        else:
            out[key] = 0.0
    return out


def spread_ranges(cfg: EnvConfig, robust: EnvConfig) -> list[str]:
    """The ranges ``robust`` spreads beyond ``cfg``'s configured value, in the schema's order."""
    off, full = off_ranges(cfg), robust.randomization.ranges.model_dump(mode="json")
    return [k for k in off if full[k] != off[k] and not (isinstance(full[k], list) and full[k][0] == full[k][1])]


def with_ranges(robust: EnvConfig, ranges: dict) -> EnvConfig:
    merged = robust.randomization.model_dump(mode="json") | {"ranges": ranges}
    return robust.model_copy(update={"randomization": RandomizationConfig.model_validate(merged)})


def worlds(cfg: EnvConfig, keys: list[str] | None = None) -> dict[str, EnvConfig]:
    """Row name → its world: ``none``, one per range (``keys``, default every range the
    randomised world spreads), ``all``."""
    robust = robust_config(cfg)
    spread = spread_ranges(cfg, robust)
    if keys is None:
        keys = spread
    unknown = [k for k in keys if k not in spread]
    if unknown:
        raise ConfigError(f"sensitivity: {', '.join(map(repr, unknown))} is not a range {RANDOMIZED_ENV_CONFIG.name} "
                          f"spreads; those are: {', '.join(spread)}")
    off, full = off_ranges(cfg), robust.randomization.ranges.model_dump(mode="json")
    rows = {"none": with_ranges(robust, off)}
    rows |= {k: with_ranges(robust, off | {k: full[k]}) for k in keys}
    rows["all"] = robust
    return rows


def paired_change(x: np.ndarray, ref: np.ndarray, resamples: int = BOOTSTRAP, seed: int = 0) -> tuple:
    """Mean of ``x − ref`` (per-episode pairs) and its 95 % bootstrap interval."""
    d = np.asarray(x, float) - np.asarray(ref, float)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), (resamples, len(d)))].mean(axis=1)
    return float(d.mean()), (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def sensitivity(agent_spec: str, env_config: str | None = None, seeds: int = 10, workers: int | None = None,
                keys: list[str] | None = None, progress: bool = True) -> dict:
    """{row: {metrics…, "lost_change", "lost_change_ci", "lost_by_scenario"}} for ``agent_spec``."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS:
        raise ConfigError(f"sensitivity: seeds must be an integer in 1..{MAX_SEEDS} (its block of validation "
                          f"seeds), got {seeds!r}")
    rows = worlds(load_env_config(env_config), keys)
    out, ref = {}, None
    for name, cfg in rows.items():
        eps = run_suite(agent_spec, cfg, seeds, workers, progress=progress, desc=f"sensitivity {name}",
                        seed_base=SENSITIVITY_SEED_BASE)
        lost = np.array([e.lost for e in eps], float)
        ref = lost if ref is None else ref
        s = summarise(eps, bootstrap=0)
        change, ci = paired_change(lost, ref)
        by_sc = {sc: float(np.mean([e.lost for e in eps if e.scenario == sc])) for sc in dict.fromkeys(e.scenario for e in eps)}
        value = cfg.randomization.ranges.model_dump(mode="json").get(name)
        out[name] = {**{m: s[m] for m in ROW_METRICS}, "range": value, "episodes": len(eps),
                     "lost_change": change, "lost_change_ci": ci, "lost_by_scenario": by_sc}
    return out


def _pct(v: float) -> str:
    return f"{100 * v:.1f} %"


def table(results: dict) -> str:
    """Overall metrics per row, then the lost rate per scenario."""
    lines = ["| randomised | range | RMS gap err [m] | in ±5 cm | collisions | target lost | Δ lost vs none [95 %] | echoed |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        rms = "—" if not math.isfinite(r["rms_gap_m"]) else f"{r['rms_gap_m']:.3f}"
        delta = "" if name == "none" else (f"{100 * r['lost_change']:+.1f} pt "
                                          f"[{100 * r['lost_change_ci'][0]:+.1f}, {100 * r['lost_change_ci'][1]:+.1f}]")
        rng = "" if r["range"] is None or name in ("none", "all") else str(r["range"])
        lines.append(f"| {name} | {rng} | {rms} | {_pct(r['in_band'])} | {_pct(r['collision_rate'])} | "
                     f"{_pct(r['lost_rate'])} | {delta} | {_pct(r['echo_frac'])} |")
    scenarios = list(next(iter(results.values()))["lost_by_scenario"])
    lines += ["", "Target lost per scenario:", "",
              "| randomised | " + " | ".join(scenarios) + " |", "|---|" + "---|" * len(scenarios)]
    for name, r in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{100 * r['lost_by_scenario'][sc]:.0f}" for sc in scenarios) + " |")
    return "\n".join(lines)


def main(agent: str, seeds: int, workers: int | None, out: str | None, env_config: str | None = None,
         keys: str | None = None) -> int:
    names = [k.strip() for k in keys.split(",") if k.strip()] if keys else None
    results = sensitivity(agent, env_config, seeds, workers, names)
    print(f"{agent}: the suite's scenarios, {seeds} validation seeds each (from {SENSITIVITY_SEED_BASE:,}), one "
          f"randomised range at a time")
    print(table(results))
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        meta = {"agent": agent, "seeds_per_scenario": seeds, "seed_base": SENSITIVITY_SEED_BASE,
                "env_config": env_config, "randomized": str(RANDOMIZED_ENV_CONFIG)}
        write_json(out, {"checked": meta, "rows": results})
    return 0
