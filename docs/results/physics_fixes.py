"""The physics fixes of issue 31, measured: the energy audit, the stops, the beam against its
published figures, turning in place and top speeds over randomised robots, and the suite's
figures of the policy shipped before the fixes, re-measured in the fixed world.

    .venv/bin/python docs/results/physics_fixes.py --suite-before OLD_EVALUATION_V2_JSON \\
        --suite-after DIR     # DIR/<agent>-<world>/metrics.json: `sonarfollow evaluate --seeds 20 [--robustness]`
    .venv/bin/python docs/results/physics_fixes.py --render   # only docs/experiments/physics-fixes.md from the JSON

The model figures are measured afresh each time (a few seconds); the suite comparison is read
from the episodes of evaluation v2 measured before the fixes (its first 20 seeds a scenario: the
suite; ``git show 2eea39f:docs/results/evaluation_v2.json``, since re-measured in the fixed
world) and from the re-measured suite.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from sonarfollow.common.jsonio import read_json, write_json
from sonarfollow.envs import robot
from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.motor import Drive
from sonarfollow.envs.robustness import robust_config
from sonarfollow.envs.world import World
from sonarfollow.evaluation.evaluate import EVAL_SEED_BASE, Episode, read_episodes, summarise_by_scenario

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
JSON = HERE / "physics_fixes.json"
MD = HERE.parent / "experiments" / "physics-fixes.md"
sys.path.insert(0, str(ROOT))  # tests/envs/energy.py: the audit the tests use

AGENTS = {"ppo": "PPO (shipped, float)", "s-path": "S-path (tuned)", "oracle": "oracle"}
METRICS = ("track_err_median_m", "left_behind_rate", "lost_rate", "in_band", "collision_rate")


def _params(over=None):
    cfg = load_env_config(overrides=over)
    return robot.make_params(cfg.robot, Drive.from_config(cfg.motor)), cfg


def measure_model() -> dict:
    from tests.envs.energy import audit, top_speed_state as _top_state

    out: dict = {"energy": {}, "stops_mm": {}}
    for h in (0.015, 0.001, 0.00025):
        n = lambda s: int(round(s / h))  # noqa: E731
        drives = {"brake stop": (None, [(0.0, 0.0, n(1.0))], True),
                  "coast stop": ({"motor": {"zero_duty": "coast"}}, [(0.0, 0.0, n(3.0))], True),
                  "full reverse": (None, [(-1.0, -1.0, n(1.0))], True),
                  "spin in place": (None, [(1.0, -1.0, n(1.5)), (0.0, 0.0, n(0.5))], False),
                  "random driving": (None, [(float(a), float(b), n(0.06))
                                            for a, b in np.random.default_rng(0).uniform(-1, 1, (60, 2))], False)}
        for name, (over, plan, top) in drives.items():
            p, cfg = _params(over)
            a = audit(p, plan, h, q0=_top_state(p, h) if top else (0.0,) * 5, eta=cfg.motor.efficiency)
            out["energy"].setdefault(name, {})[str(h)] = {
                "kinetic_max_j": a.kinetic_max_j, "battery_j": a.battery_j, "friction_j": a.friction_j,
                "armature_j": a.armature_j, "gearbox_j": a.gearbox_j, "created_j": a.created_j,
                "created_pct_of_ke": 100 * a.created_frac}
    for mode in ("brake", "coast"):
        p, _ = _params({"motor": {"zero_duty": mode}})
        h = 0.001
        q = _top_state(p, h)
        core = robot.PyCore(p)
        core.set_state(q[3], q[4], (0.0,) * 6)
        core.hold(0.0, 0.0, h)
        v, x = q[:3], 0.0
        for _ in range(5000):
            nv = core.step(*v)[:3]
            x += 0.5 * h * (v[0] + nv[0])
            v = nv
        out["stops_mm"][mode] = 1000 * x
    cfg = robust_config(load_env_config())
    spins, tops = [], []
    for seed in range(200):
        w = World(cfg, np.random.default_rng(seed), "cruise")
        tops.append(w.top_speed_m_s())
        for _ in range(20):
            w.step_period(1.0, -1.0)
        spins.append(abs(w.body.angular_velocity))
    out["randomised_robots"] = {"n": 200, "spin_rad_s_min": min(spins), "spin_rad_s_median": float(np.median(spins)),
                                "top_speed_min": min(tops), "top_speed_median": float(np.median(tops)),
                                "top_speed_max": max(tops), "below_leader_max_share": float(np.mean(np.array(tops) < 0.7))}
    return out


def _overall(eps) -> dict:
    by = summarise_by_scenario(eps, bootstrap=1000)
    o = by["overall"]
    row = {m: [o[m], *o[m + "_ci"]] for m in METRICS}
    if "infeasible" in by:
        row["feasible_episodes"] = by["feasible"]["episodes"] if "feasible" in by else 0
        row["infeasible_episodes"] = by["infeasible"]["episodes"]
        row["left_behind_feasible"] = by["feasible"]["left_behind_rate"] if "feasible" in by else None
    return row


def measure_suite(before: Path, after: Path) -> dict:
    old = read_json(before)
    fields = set(Episode.__dataclass_fields__)
    out = {}
    for agent, name in AGENTS.items():
        for world in ("nominal", "randomised"):
            rows = old["worlds"][world][name]
            rows = rows["episodes"] if isinstance(rows, dict) else rows
            eps = [Episode(**{k: v for k, v in e.items() if k in fields}) for e in rows]
            suite = [e for e in eps if (e.seed - EVAL_SEED_BASE) % 1000 < 20]
            out[f"{agent}/{world}"] = {"before": _overall(suite),
                                       "after": _overall(read_episodes(after / f"{agent}-{world}" / "metrics.json"))}
    return out


def _ci(v) -> str:
    return f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"


def render(data: dict) -> str:
    e = data["model"]["energy"]
    lines = ["<!-- GENERATED by docs/results/physics_fixes.py from physics_fixes.json -- do not edit -->",
             "# Physics fixes (issue 31), measured", "",
             "## Energy: what the battery gives is the kinetic energy plus every loss", "",
             "Energy created = battery energy − (ΔKE + friction + armature heat + gearbox loss), over each drive, as a",
             "share of the drive's largest kinetic energy (`tests/envs/energy.py`'s audit on the Python reference core).",
             "The error is the integrator's and shrinks with the step: the tests hold it under 0.5 % at 0.25 ms.", "",
             "| drive | KE max [J] | battery [J] | friction [J] | armature [J] | gearbox [J] | created, h = 15 ms | 1 ms | 0.25 ms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, per in e.items():
        f = per["0.00025"]
        lines.append(f"| {name} | {f['kinetic_max_j']:.3f} | {f['battery_j']:.3f} | {f['friction_j']:.3f} | "
                     f"{f['armature_j']:.3f} | {f['gearbox_j']:.3f} | "
                     + " | ".join(f"{per[h]['created_pct_of_ke']:+.2f} %" for h in ("0.015", "0.001", "0.00025")) + " |")
    s, r = data["model"]["stops_mm"], data["model"]["randomised_robots"]
    lines += ["", f"Stops from the top speed at h = 1 ms: brake {s['brake']:.1f} mm, coast {s['coast']:.1f} mm "
              "(an independent RK4 integration with the gearbox's efficiency on the power flow: 36.6 mm, 324 mm).", "",
              "## Randomised robots", "",
              f"Over {r['n']} randomised robots (`robust_config`): full opposite duty spins every one (slowest "
              f"{r['spin_rad_s_min']:.2f} rad/s after 1.2 s, median {r['spin_rad_s_median']:.2f}); straight-line top "
              f"speed {r['top_speed_min']:.3f}–{r['top_speed_max']:.3f} m/s, median {r['top_speed_median']:.3f}; "
              f"{100 * r['below_leader_max_share']:.0f} % are slower than the leader's 0.70 m/s.", "",
              "## The suite's figures, before and after the fixes", "",
              "The policy shipped before the fixes and the baselines on the suite (9 scenarios × 20 seeds, 95 % "
              "bootstrap intervals), in the world before the fixes (evaluation v2's episodes) and in the fixed one.", "",
              "| agent, world | | track err p50 [m] | left behind | echo lost | in ±5 cm | collisions | feasible / infeasible episodes | left behind, feasible |",
              "|---|---|---|---|---|---|---|---|---|"]
    for key, row in data["suite"].items():
        for when in ("before", "after"):
            v = row[when]
            feas = (f"{v['feasible_episodes']} / {v['infeasible_episodes']}" if "infeasible_episodes" in v else "—")
            lb = (f"{100 * v['left_behind_feasible']:.1f} %" if v.get("left_behind_feasible") is not None else "—")
            lines.append(f"| {key if when == 'before' else ''} | {when} | " + " | ".join(
                _ci(v[m]) if m == "track_err_median_m" else
                f"{100 * v[m][0]:.1f} % [{100 * v[m][1]:.1f}, {100 * v[m][2]:.1f}]" for m in METRICS)
                + f" | {feas} | {lb} |")
    retrain = ROOT / "docs" / "experiments" / "retrain-fixed-world"
    cmp = read_json(retrain / "compare_vs_shipped.json")
    lines += ["", "## Retraining in the fixed world", "",
              "`sonarfollow train --seeds 0,1,2` in the fixed world (3.0 M steps each; the run reports and the seeds "
              "table are in [retrain-fixed-world/](retrain-fixed-world/report.md)); the best on its own validation "
              "score, seed 0, against the shipped policy on the same validation seeds (`sonarfollow compare`, 20 a "
              "scenario, `compare_vs_shipped.json`):", "",
              "| policy | world | score | track err p50 [m] | left behind | echo lost | in ±5 cm |", "|---|---|---|---|---|---|---|"]
    for group in ("old", "new"):
        for name, worlds in cmp[group].items():
            for world in ("nominal", "randomised", "both"):
                w = worlds[world]
                lines.append(f"| {name if world == 'nominal' else ''} | {world} | {w['score']:.3f} | "
                             f"{w['track_err_median_m']:.3f} | {100 * w['left_behind_rate']:.1f} % | "
                             f"{100 * w['lost_rate']:.1f} % | {100 * w['in_band']:.1f} % |")
    lines += ["", "The retrained policy is worse on validation (in the randomised world it leaves the leader behind "
              "in 10 episodes the shipped one follows, none the other way: McNemar p 0.002), so the shipped policy "
              "stays; its firmware header is re-exported in the fixed world (quantisation-aware fine-tuning "
              "rolls out in it)."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--suite-before", type=Path, default=HERE / "evaluation_v2.json")
    ap.add_argument("--suite-after", type=Path, default=None)
    args = ap.parse_args()
    if not args.render:
        if args.suite_after is None:
            ap.error("--suite-after DIR is needed to measure (or --render)")
        write_json(JSON, {"model": measure_model(), "suite": measure_suite(args.suite_before, args.suite_after)})
    MD.write_text(render(read_json(JSON)))
    print(f"wrote {MD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
