"""The run report: one Markdown file with the metric table of every controller, plots, the
training curve and the firmware's footprint."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sonarfollow.evaluation.evaluate import comparison_table, markdown_table, multi_seed_table  # noqa: E402
from sonarfollow.evaluation.paired import paired_table  # noqa: E402
from sonarfollow.evaluation.score import SCORE_FORMULA  # noqa: E402
from sonarfollow.contract import UNO  # noqa: E402

LABELS = {"baseline": "S-path (baseline, tuned)", "baseline-source": "S-path (source's parameters)",
          "oracle": "oracle (true leader pose: the bound)", "evaluate": "PPO float", "int8": "PPO int8 (host, C kernel)",
          "loop": "firmware in the loop (simavr)"}


def _training_curve(curve, path: Path) -> bool:
    if not curve:
        return False
    steps, score, rms = zip(*curve)
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(steps, score, marker="o", label=f"score: {SCORE_FORMULA}")
    ax.plot(steps, [-r for r in rms], marker=".", label="−in-beam RMS gap error [m]")
    ax.set_xlabel("environment steps")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


PAIRS = (("PPO float vs S-path", "ppo-float", "s-path"), ("PPO int8 vs float", "int8-host", "ppo-float"),
         ("firmware vs float", "firmware", "ppo-float"))
"""The report's paired comparisons: (row, A's eval folder, B's)."""


def paired_rows(eval_dir: Path) -> dict:
    """:func:`~sonarfollow.evaluation.paired.paired` of every pair in :data:`PAIRS` whose two
    evaluations are there (the same suite seeds)."""
    from sonarfollow.evaluation.evaluate import read_episodes
    from sonarfollow.evaluation.paired import PairingError, paired

    rows = {}
    for name, a, b in PAIRS:
        fa, fb = eval_dir / a / "metrics.json", eval_dir / b / "metrics.json"
        if fa.is_file() and fb.is_file():
            try:
                rows[name] = paired(read_episodes(fa), read_episodes(fb))
            except (PairingError, ValueError):
                continue  # evaluated on other seeds (another --seeds), or before v2: nothing to pair
    return rows


def write_report(pipe) -> Path:
    st = pipe.state
    d = pipe.dir
    rel = lambda p: os.path.relpath(p, d)  # noqa: E731
    lines = [f"# sonarfollow run report: `{d.name}`", ""]
    lines.append(f"Suite: {len(pipe.env_cfg.episode.scenarios)} scenarios × {pipe.seeds} held-out seeds, "
                 f"{pipe.env_cfg.episode.duration_s:.0f} s episodes{' (--quick)' if pipe.quick else ''}.")
    lines.append("")
    summaries = {LABELS[k]: st[k]["result"]["overall"] for k in LABELS if k in st and "overall" in st[k]["result"]}
    if summaries:
        lines += ["## Metrics (overall)", "", "Each figure with its 95 % bootstrap interval over episodes.", "",
                  comparison_table(summaries), ""]
    pairs = paired_rows(d / "eval")
    if pairs:
        lines += ["## Paired comparisons (the same episodes)", "",
                  "Median tracking error ratio and failure-rate differences, 95 % paired bootstrap intervals; "
                  "exact McNemar test on the episodes where only one of the two failed.", "",
                  paired_table(pairs), ""]
    rob = dict(st.get("robustness", {}).get("result") or {})
    split = rob.pop("feasibility", None)
    if rob:
        lines += ["## Robustness suite (the same scenarios in seeded randomised worlds, seeds 3,000,000+)", "",
                  comparison_table({LABELS[k]: v for k, v in rob.items()}), ""]
    if split:
        rows = {f"{LABELS[k]}, {what}": s[part] for part, what in (("feasible", "robot could follow"),
                                                                    ("infeasible", "leader outran the robot"))
                for k, s in split.items() if part in s}
        lines += ["### The episodes the robot could follow, and those it could not (pooled: the leader's peak "
                  "speed against this robot's top speed)", "", comparison_table(rows), ""]
    seeds = st.get("seeds", {}).get("result", {}).get("per_seed")
    if seeds:
        chosen = st["seeds"]["result"]["chosen_seed"]
        lines += [f"## Every training seed ({len(seeds)}; seed {chosen} chosen on its validation score)", "",
                  "### float", "", multi_seed_table({k: v["float"] for k, v in seeds.items()}), "",
                  "### int8 (host, C kernel)", "", multi_seed_table({k: v["int8"] for k, v in seeds.items()}, "int8"), ""]
    for key, label in LABELS.items():
        if key in st and "by_scenario" in st[key]["result"]:
            lines += [f"### {label} per scenario", "", markdown_table(st[key]["result"]["by_scenario"]), ""]
    lines += ["## Plots", ""]
    for key, folder in (("baseline", "s-path"), ("evaluate", "ppo-float"), ("loop", "firmware")):
        if key in st:
            for png in ("gap", "trajectories"):
                p = d / "eval" / folder / f"{png}.png"
                if p.exists():
                    lines.append(f"![{LABELS[key]} {png}]({rel(p)})")
    lines.append("")
    tr = st.get("train", {}).get("result", {})
    if "steps" in tr:
        lines += ["## Training", ""]
        for seed, r in tr.get("seeds", {"": tr}).items():
            lines.append(f"* seed {seed}: {r['steps']} steps in {r['train_seconds']:.0f} s of training "
                         f"(best model at step {r.get('best_step')}, validation score {r.get('best_score')})")
        lines.append("")
        if _training_curve(tr.get("curve"), d / "training_curve.png"):
            lines += ["![training curve](training_curve.png)", ""]
    elif tr:
        lines += ["## Training", "", f"skipped: the shipped policy `{tr.get('shipped')}`", ""]
    ex = st.get("export", {}).get("result")
    if ex:
        er, ed = ex["error_rollouts"], ex["error_random"]
        lines += ["## Export", "", f"actor {' → '.join(map(str, ex['sizes']))}, model data {ex['flash_bytes']} B flash, "
                  f"{ex['sram_bytes']} B SRAM buffers; float vs int8 duty error on rollouts max {er['max']:.4f} / "
                  f"mean {er['mean']:.5f}, on random inputs max {ed['max']:.4f} / mean {ed['mean']:.5f}", ""]
    fw = st.get("firmware", {}).get("result")
    if fw:
        lines += [f"## Firmware ({UNO.name}: {UNO.flash_b:,} B flash, {UNO.sram_b:,} B SRAM)", "", "| build | flash | static SRAM |",
                  "|---|---|---|"]
        for k, v in fw.items():
            lines.append(f"| {k} | {v['flash_bytes']} B | {v['sram_bytes']} B |")
        cyc = st.get("loop", {}).get("result", {}).get("firmware")
        if cyc:
            lines += ["", f"cycles (median, in the loop): {cyc['infer_cycles']} per inference, "
                      f"{cyc['step_cycles']} per control step (of 960,000 in a 60 ms period at 16 MHz)"]
        if cyc and "stack_b" in cyc and "policy" in fw:
            used = fw["policy"]["sram_bytes"] + cyc["stack_b"]
            lines += ["", f"stack (deepest over the suite's episodes in the loop, interrupts included): "
                      f"{cyc['stack_b']} B; with the static SRAM {used} B of {UNO.sram_b:,} ({100 * used / UNO.sram_b:.1f} %)"]
        lines.append("")
    lines += ["## Stages", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v['seconds']} |" for k, v in st.items()]
    path = d / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
