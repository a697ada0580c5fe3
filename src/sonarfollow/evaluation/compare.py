"""``sonarfollow compare``: choose between training configs (or models) without the suite.

Every run's kept model is evaluated in the nominal world and in seeded randomised worlds on
validation seeds apart from the suite, the robustness suite and those that chose the kept model
during training (``COMPARE_SEED_BASE``); per config, the mean, min and max over its
runs of the selection :func:`~sonarfollow.evaluation.score.score` and the metrics behind it, in each
world and averaged over the two (``both``: what training's finalists are chosen by).

Every group's runs meet the same episodes, so each group of one run (a model, or an agent such
as ``s-path``: :data:`~sonarfollow.agents.registry.NAMED_AGENTS`) is also compared with the first such group episode by episode
(:func:`sonarfollow.evaluation.paired.paired`: the paired intervals of the tracking-error ratio and
of the failure-rate differences, exact McNemar tests), per world (``paired`` in the JSON)."""

from __future__ import annotations

from pathlib import Path

from sonarfollow.agents.registry import model_in_spec
from sonarfollow.evaluation.evaluate import COMPARE_SEED_BASE as SEED_BASE, check_seeds
from sonarfollow.evaluation.score import WORLD_METRICS, WORLDS, score_worlds
from sonarfollow.envs.config import ConfigError, load_env_config
from sonarfollow.common.jsonio import check_output_file, write_json

KEYS = ("score", *WORLD_METRICS)


def parse_groups(specs: list[str]) -> dict[str, list[Path | str]]:
    """``NAME=RUN[,RUN...]`` (each a run folder or model .zip) into {name: runs}."""
    groups: dict[str, list[Path]] = {}
    for spec in specs:
        name, sep, runs = spec.partition("=")
        if not sep or not name or not runs:
            raise ConfigError(f"compare: {spec!r} is not NAME=RUN[,RUN...]")
        if name == "paired":
            raise ConfigError("compare: 'paired' names the paired comparisons in the results: call the group otherwise")
        for r in runs.split(","):
            if model_in_spec(r) is None:  # an agent such as s-path, oracle, ppo, firmware
                groups.setdefault(name, []).append(r)
                continue
            if not Path(r).exists():
                raise ConfigError(f"compare: {name}: no run or model at {r}")
            groups.setdefault(name, []).append(Path(r))
    return groups


def compare(groups: dict[str, list[Path | str]], seeds: int = 20, workers: int | None = None,
            progress: bool = True, env_config: str | None = None) -> dict:
    """{name: {run: {world: metrics}}} on the validation seeds (``seeds`` per scenario), in the
    env config's world (``env_config``: a partial YAML over the default; its randomisation off),
    fully randomised, and both (:func:`~sonarfollow.evaluation.score.score_worlds`); and ``paired``:
    {"A vs B": {world: paired result}} for the groups of one run, each against the first."""
    from sonarfollow.evaluation.paired import paired

    check_seeds("compare", seeds)
    env_cfg = load_env_config(env_config)
    out: dict = {}
    singles: dict[str, dict] = {}
    for name, runs in groups.items():
        for run in runs:
            eps: dict = {}
            out.setdefault(name, {})[str(run)] = score_worlds(str(run), env_cfg, seeds, SEED_BASE, workers, progress,
                                                              desc=f"{name} {Path(str(run)).name}", episodes=eps)
            if len(runs) == 1:
                singles[name] = eps
    names = list(singles)
    pairs = {f"{a} vs {names[0]}": {w: paired(singles[a][w], singles[names[0]][w]) for w in WORLDS}
             for a in names[1:]}
    if pairs:
        out["paired"] = pairs
    return out


def table(results: dict) -> str:
    from sonarfollow.evaluation.paired import paired_table

    lines = ["| config | world | " + " | ".join(KEYS) + " |", "|---|---|" + "---|" * len(KEYS)]
    for name, runs in results.items():
        if name == "paired":
            continue
        for world in (*WORLDS, "both"):
            cells = []
            for k in KEYS:
                v = [r[world][k] for r in runs.values()]
                cells.append(f"{sum(v) / len(v):.3f} ({min(v):.3f}–{max(v):.3f})")
            lines.append(f"| {name} ({len(runs)}) | {world} | " + " | ".join(cells) + " |")
    for world in WORLDS if "paired" in results else ():
        rows = {name: r[world] for name, r in results["paired"].items()}
        lines += ["", f"Paired, {world} world (the same episodes):", "", paired_table(rows)]
    return "\n".join(lines)


def main(specs: list[str], seeds: int, workers: int | None, out: str | None, env_config: str | None = None) -> int:
    if out:
        check_output_file(out)  # before the work, not after it
    groups = parse_groups(specs)
    results = compare(groups, seeds, workers, env_config=env_config)
    text = table(results)
    print(text)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        write_json(out, results)
    return 0
