"""``sonarfollow sensitivity``: which uncertain parameter costs an agent what.

The robustness world draws every range of ``configs/env/randomized.yaml`` at once, so its table
says how much the agent loses but not to what. This runs the suite once per range: that range
drawn as in the randomised world, every other parameter at its configured value. Every row makes
the same random draws in the same order — an episode's parameters (:func:`~sonarfollow.envs.
world.draw_randomization`), then its scenario, then per period the sonars' noise and dropouts
and the latency jitter (:func:`~sonarfollow.envs.robustness.off_ranges` keeps that draw where the
jitter is off) — so on a given seed a range takes the very value it takes in the fully
randomised world, and two rows differ by that one parameter (common random numbers). The rows:

* ``none``: every range off (the configured world, on the same seeds): the reference;
* one row per range the randomised world spreads;
* ``all``: the whole randomised world (what ``evaluate --robustness`` runs, on other seeds).

``--leave-out`` runs the complement, for effects that only show together: ``all`` first (the
reference), then ``all but <range>`` per range, then ``none``. ``--groups`` draws the robot's,
drive's and floor's ranges together, and the sonars' (:data:`SENSING`) together.

A row's change in lost rate against the reference row (``none``; with ``--leave-out``, ``all``) is
tested pair by pair (the same (scenario, seed)): the episodes it loses that the reference keeps
against those it keeps that the reference loses, an exact two-sided sign test (McNemar's), the
p-values Holm-adjusted over every other row (``all`` included; with ``--leave-out``, ``none``).
The seeds are validation seeds of the command's own
(:data:`~sonarfollow.evaluation.evaluate.SENSITIVITY_SEED_BASE`), apart from the suites and from every
choice the training makes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sonarfollow.evaluation.evaluate import (DEFAULT_SEEDS, OVERALL, SENSITIVITY_SEED_BASE, check_seeds, run_suite,
                                         summarise_by_scenario)
from sonarfollow.envs.config import CONFIG_DIR, ConfigError, EnvConfig, load_env_config
from sonarfollow.envs.robustness import RANDOMIZED_ENV_CONFIG, nominal_config, off_ranges, robust_config, with_ranges
from sonarfollow.common.jsonio import check_output_file, write_json

ROW_METRICS = ("track_err_median_m", "left_behind_rate", "in_band", "collision_rate", "lost_rate", "echo_frac")
SENSING = ("beam_width_frac", "max_incidence_deg", "corner_echo_range_m", "sonar_noise_std_m", "mount_yaw_deg",
           "mount_offset_m", "temperature_c")
"""The ranges of the sonars (temperature: the speed of sound); ``groups`` rows draw these, or all
the others (robot, drive, floor, latency)."""
ALPHA = 0.05
"""A row's change in loss is marked when its Holm-adjusted p-value is below this."""


def spread_ranges(cfg: EnvConfig, robust: EnvConfig) -> list[str]:
    """The ranges ``robust`` sets otherwise than "off" (:func:`off_ranges`), in the schema's order."""
    off, full = off_ranges(cfg), robust.randomization.ranges.model_dump(mode="json")
    return [k for k in off if full[k] != off[k]]


def worlds(cfg: EnvConfig, keys: list[str] | None = None, leave_out: bool = False,
           groups: bool = False) -> dict[str, EnvConfig]:
    """Row name → its world, the reference first. One at a time: ``none``, one row per range
    (``keys``, default every range the randomised world spreads), ``all``. ``leave_out``: ``all``,
    one row ``all but <range>`` per range (every other range drawn), ``none``. ``groups``: ``none``,
    ``drive and floor`` (every spread range but the sonars'), ``sensing`` (:data:`SENSING`), ``all``."""
    robust = robust_config(cfg)
    spread = spread_ranges(cfg, robust)
    off, full = off_ranges(cfg), robust.randomization.ranges.model_dump(mode="json")

    def drawing(names) -> EnvConfig:
        return with_ranges(robust, off | {k: full[k] for k in names})

    if groups:
        if keys is not None or leave_out:
            raise ConfigError("sensitivity: --groups draws fixed groups of ranges; it takes neither --ranges nor "
                              "--leave-out")
        return {"none": drawing([]), "drive and floor": drawing([k for k in spread if k not in SENSING]),
                "sensing": drawing([k for k in spread if k in SENSING]), "all": drawing(spread)}
    if keys is None:
        keys = spread
    if not keys:
        raise ConfigError(f"sensitivity: no range named; {RANDOMIZED_ENV_CONFIG.name} spreads {', '.join(spread)}")
    unknown = [k for k in keys if k not in spread]
    if unknown:
        what = "is not a range" if len(unknown) == 1 else "are not ranges"
        raise ConfigError(f"sensitivity: {', '.join(map(repr, unknown))} {what} {RANDOMIZED_ENV_CONFIG.name} "
                          f"spreads; those are: {', '.join(spread)}")
    # drawing(spread) = robust when it spreads every range
    if leave_out:
        return {"all": drawing(spread), **{f"all but {k}": drawing([j for j in spread if j != k]) for k in keys},
                "none": drawing([])}
    return {"none": drawing([]), **{k: drawing([k]) for k in keys}, "all": drawing(spread)}


def sign_test(more: int, fewer: int) -> float:
    """Exact two-sided p-value of ``more`` against ``fewer`` discordant pairs (McNemar's test)."""
    from sonarfollow.evaluation.paired import mcnemar_p

    return mcnemar_p(more, fewer)


def holm(p: dict[str, float]) -> dict[str, float]:
    """Holm's step-down adjustment of a family of p-values (monotone, capped at 1)."""
    out, running = {}, 0.0
    for rank, (name, v) in enumerate(sorted(p.items(), key=lambda kv: kv[1])):
        running = max(running, min(1.0, (len(p) - rank) * v))
        out[name] = running
    return out


def sensitivity(agent_spec: str, env_config: str | None = None, seeds: int = DEFAULT_SEEDS, workers: int | None = None,
                keys: list[str] | None = None, progress: bool = True, leave_out: bool = False,
                groups: bool = False) -> dict:
    """{row: {metrics…, "episodes", "range", "lost_more", "lost_fewer", "lost_p", "lost_p_holm",
    "by_scenario", "lost_episodes"}} for ``agent_spec``, the changes against the first row
    (:func:`worlds`; its ``lost_p_holm`` is None). ``range``: the row's range as the whole
    randomised world draws it — drawn alone, or (``all but``) the one left out. An int8 agent is
    quantised once, in the configured world, so that every row runs the same integers."""
    check_seeds("sensitivity", seeds)
    cfg = load_env_config(env_config)
    rows = worlds(cfg, keys, leave_out, groups)
    agent_kw = {}
    if agent_spec.startswith("int8"):
        from sonarfollow.agents.registry import make_agent

        agent_kw = {"quant_model": make_agent(agent_spec, nominal_config(cfg)).q}
    drawn = rows["all"].randomization.ranges.model_dump(mode="json")  # a row's range as the whole world draws it
    out, ref = {}, None
    for name, row_cfg in rows.items():
        eps = run_suite(agent_spec, row_cfg, seeds, workers, agent_kw, progress=progress, desc=f"sensitivity {name}",
                        seed_base=SENSITIVITY_SEED_BASE)
        lost = np.array([e.lost for e in eps], bool)
        ref = lost if ref is None else ref
        by = summarise_by_scenario(eps, bootstrap=0)
        more, fewer = int(np.sum(lost & ~ref)), int(np.sum(~lost & ref))
        out[name] = {**{m: by["overall"][m] for m in ROW_METRICS}, "episodes": len(eps),
                     "range": drawn.get(name.removeprefix("all but ")),
                     "lost_more": more, "lost_fewer": fewer, "lost_p": sign_test(more, fewer),
                     "by_scenario": {sc: {m: r[m] for m in ("track_err_median_m", "lost_rate")}
                                     for sc, r in by.items() if sc not in OVERALL},
                     "lost_episodes": [[e.scenario, e.seed] for e in eps if e.lost]}
    reference = next(iter(out))
    adjusted = holm({name: r["lost_p"] for name, r in out.items() if name != reference})
    for name, r in out.items():
        r["lost_p_holm"] = adjusted.get(name)
    return out


def _pct(v: float) -> str:
    return f"{100 * v:.1f} %"


def table(results: dict) -> str:
    """Overall metrics per row (the change in loss: episodes lost more / fewer than the first
    row, the Holm-adjusted p; * below ``ALPHA``), then the echo-lost rate and median tracking error per scenario."""
    lines = ["| randomised | range | track err p50 [m] | left behind | in ±5 cm | collisions | echo lost | "
             "lost more / fewer | p (Holm) | echoed |", "|---|---|---|---|---|---|---|---|---|---|"]
    reference = next(iter(results))
    for name, r in results.items():
        err = "—" if not math.isfinite(r["track_err_median_m"]) else f"{r['track_err_median_m']:.3f}"
        rng = "" if r["range"] is None or name in ("none", "all") else str(r["range"])
        if name == reference:
            change = p = ""
        else:
            change = f"{r['lost_more']} / {r['lost_fewer']}"
            p = f"{r['lost_p_holm']:.2f}" + (" *" if r["lost_p_holm"] < ALPHA else "")
        lines.append(f"| {name} | {rng} | {err} | {_pct(r['left_behind_rate'])} | {_pct(r['in_band'])} | "
                     f"{_pct(r['collision_rate'])} | "
                     f"{_pct(r['lost_rate'])} | {change} | {p} | {_pct(r['echo_frac'])} |")
    scenarios = list(next(iter(results.values()))["by_scenario"])
    for title, metric, fmt in (("Echo lost per scenario [%]", "lost_rate", lambda v: f"{100 * v:.0f}"),
                               ("Median tracking error per scenario [m]", "track_err_median_m",
                                lambda v: "—" if not math.isfinite(v) else f"{v:.3f}")):
        lines += ["", f"{title}:", "", "| randomised | " + " | ".join(scenarios) + " |",
                  "|---|" + "---|" * len(scenarios)]
        for name, r in results.items():
            lines.append(f"| {name} | " + " | ".join(fmt(r["by_scenario"][sc][metric]) for sc in scenarios) + " |")
    return "\n".join(lines)


def main(agent: str, seeds: int, workers: int | None, out: str | None, env_config: str | None = None,
         keys: str | None = None, leave_out: bool = False, groups: bool = False) -> int:
    if out:
        check_output_file(out)  # before the work, not after it
    names = None if keys is None else [k.strip() for k in keys.split(",") if k.strip()]
    results = sensitivity(agent, env_config, seeds, workers, names, leave_out=leave_out, groups=groups)
    how = ("the drive and floor's ranges, then the sonars'" if groups else
           "every randomised range but one" if leave_out else "one randomised range at a time")
    print(f"{agent}: the suite's scenarios, {seeds} validation seeds each (from {SENSITIVITY_SEED_BASE:,}), {how}")
    print(table(results))
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        meta = {"agent": agent, "seeds_per_scenario": seeds, "seed_base": SENSITIVITY_SEED_BASE,
                "env_config": env_config, "randomized": str(RANDOMIZED_ENV_CONFIG.relative_to(CONFIG_DIR.parent)),
                "leave_out": leave_out, "groups": groups}
        write_json(out, {"checked": meta, "rows": results})
    return 0
