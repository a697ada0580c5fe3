"""``sonarfollow fidelity``: is the int8 policy (on the host, and the firmware in the loop) as
good as the float one, by a bar the episodes can resolve (evaluation v2)?

Float, int8 and (with ``--firmware``) the firmware run on the same validation seeds
(:data:`FIDELITY_SEED_BASE`, apart from every other block), in the nominal world and in seeded
randomised worlds. Per world, each against float, paired by episode
(:func:`sonarfollow.evaluation.paired.paired`): PASS when, on at least
:data:`~sonarfollow.evaluation.paired.FIDELITY_EPISODES` paired episodes, the 95 % interval of the
median-tracking-error ratio lies within [0.95, 1.05] and neither left behind, echo lost nor
collisions is worse by an exact McNemar test at p < 0.05.

``sonarfollow int8-check`` (the floor from perturbed float copies) stays: it says how much any
change of the policy moves the closed loop; this says whether int8's change is one users see.
"""

from __future__ import annotations

from pathlib import Path

from sonarfollow.evaluation.evaluate import VALIDATION_SEED_BASE, check_seeds, run_suite
from sonarfollow.evaluation.paired import FIDELITY_EPISODES, fidelity, paired, paired_table
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.robustness import nominal_config
from sonarfollow.common.jsonio import check_output_file, write_json

FIDELITY_SEED_BASE = VALIDATION_SEED_BASE + 400
"""Validation seeds per scenario + 400..599: the fidelity bar's (100 per scenario: 900 episodes)."""
DEFAULT_SEEDS = 100
WORLDS = ("nominal", "randomised")


def _int8_model(model: str | Path | None, env_cfg, qat):
    """The int8 model to check: the committed header's for the shipped policy (what the firmware
    holds), else the model quantised as the export does (``Int8Agent.from_model``)."""
    if model is None:
        from sonarfollow.common.paths import GENERATED_DIR
        from sonarfollow.export.cgen import load_header_model

        return load_header_model(GENERATED_DIR)
    from sonarfollow.agents.int8 import Int8Agent

    return Int8Agent.from_model(str(model), env_cfg, qat=qat).q


def check(model: str | Path | None = None, seeds: int = DEFAULT_SEEDS, firmware: bool = False,
          workers: int | None = None, env_config: str | None = None, qat=None, progress: bool = True) -> dict:
    """{world: {"int8 vs float": paired result + verdict, ["firmware vs float": ...]}}."""
    from sonarfollow.export.actor import resolve_model

    model = None if model in ("ppo", "default") else model
    check_seeds("fidelity", seeds, most=200)
    if model is None and qat is not None:
        raise ValueError("fidelity --qat: the shipped policy is checked as its committed header holds it; "
                         "--qat applies with --model")
    env_cfg = nominal_config(load_env_config(env_config))
    if firmware and model is not None:
        raise ValueError("fidelity --firmware checks the firmware built from the committed header: the shipped "
                         "policy (ship a model first to check its firmware)")
    path = resolve_model(model)
    q = _int8_model(model, env_cfg, qat)
    agents = {"float": (str(path), {}), "int8": (f"int8:{path}", {"quant_model": q})}
    if firmware:
        agents["firmware"] = ("firmware", {})
    out: dict = {}
    for world in WORLDS:
        eps = {name: run_suite(spec, env_cfg, seeds, workers, kw, progress=progress, desc=f"{name} {world}",
                               robustness=world == "randomised", seed_base=FIDELITY_SEED_BASE)
               for name, (spec, kw) in agents.items()}
        out[world] = {}
        for name in agents:
            if name != "float":
                r = paired(eps[name], eps["float"])
                out[world][f"{name} vs float"] = {**r, "verdict": fidelity(r)}
    return out


def table(results: dict) -> str:
    lines = []
    for world, rows in results.items():
        lines += [f"### {world}", "", paired_table(rows), ""]
        for name, r in rows.items():
            v = r["verdict"]
            lines.append(f"* {name}: **{'PASS' if v['passes'] else 'FAIL'}**"
                         + ("" if v["passes"] else " — " + "; ".join(v["fails"])))
        lines.append("")
    return "\n".join(lines)


def main(model: str | None, seeds: int, firmware: bool, workers: int | None, out: str | None,
         env_config: str | None = None, qat=None) -> int:
    """Print the verdicts (and write the JSON to ``out``); exit status 1 when any fails."""
    if out:
        check_output_file(out)
    results = check(model, seeds, firmware, workers, env_config, qat)
    print(f"fidelity against float, {seeds} validation seeds per scenario (from {FIDELITY_SEED_BASE:,}); the bar: "
          f">= {FIDELITY_EPISODES} paired episodes per world, the tracking-error ratio's 95 % interval within "
          "[0.95, 1.05], no outcome worse by McNemar p < 0.05\n")
    print(table(results))
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        write_json(out, {"checked": {"model": model, "seeds_per_scenario": seeds, "seed_base": FIDELITY_SEED_BASE,
                                     "firmware": firmware, "env_config": env_config}, **results})
    failed = [f"{w}: {n}" for w, rows in results.items() for n, r in rows.items() if not r["verdict"]["passes"]]
    return 1 if failed else 0
