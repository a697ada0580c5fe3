"""Plots of evaluation episodes: gap over time with the safety band, top-down trajectories."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _first_per_scenario(eps):
    seen = {}
    for e in eps:
        seen.setdefault(e.scenario, e)
    return list(seen.values())


def gap_over_time(eps, env_cfg, path: Path, title: str = "") -> None:
    sel = _first_per_scenario(eps)
    d, band = env_cfg.reward.safety_distance_m, env_cfg.reward.band_m
    fig, axes = plt.subplots(len(sel), 1, figsize=(8, 1.8 * len(sel)), sharex=True, squeeze=False)
    for ax, e in zip(axes[:, 0], sel):
        t, g = e.trace["t"], e.trace["gap"]
        ax.axhspan(d - band, d + band, color="tab:green", alpha=0.25, lw=0)
        ax.axhline(d, color="tab:green", lw=0.8)
        ax.plot(t, g, lw=1.0)
        lost = [gi if not v else None for gi, v in zip(g, e.trace["visible"])]
        ax.plot(t, [x if x is not None else float("nan") for x in lost], color="tab:red", lw=1.5)
        ax.set_ylim(0, min(4.0, max(1.2, max(g) * 1.05)))
        ax.set_ylabel("gap [m]")
        ax.set_title(f"{e.scenario} (seed {e.seed})", fontsize=8, loc="left")
    axes[-1, 0].set_xlabel("time [s]  (red: leader out of every sonar ray)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def trajectories(eps, path: Path, title: str = "") -> None:
    sel = _first_per_scenario(eps)
    cols = min(4, len(sel))
    rows = (len(sel) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, e in zip(axes.flat, sel):
        ax.axis("on")
        tr = e.trace
        ax.plot(tr["lx"], tr["ly"], color="tab:red", lw=1, label="leader")
        ax.plot(tr["fx"], tr["fy"], color="tab:blue", lw=1, label="follower")
        ax.plot(tr["fx"][:1], tr["fy"][:1], "o", color="tab:blue", ms=3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(e.scenario, fontsize=8)
        ax.tick_params(labelsize=6)
    axes.flat[0].legend(fontsize=6)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
