"""Golden trajectories: digests of seeded rollouts of ``SonarFollow-v0``, recorded on the pure
Python physics before the compiled core existed (``golden_trajectories.json``). A speed-up must
leave every one of them unchanged, bit for bit (``test_golden.py``).

Each case is a config (nominal, randomised, crosstalk, actuation delay), a scenario and a seed;
~300 steps of seeded random actions (with held repeats and zero duties, so the hold cache, the
dead-band and coasting are exercised), resets included. The digest hashes, per step, the
observation's bytes, the reward and its terms, termination and truncation, the poses, velocities,
energy, ticks, echo widths, gap and bearing as IEEE doubles.

The digest is of IEEE doubles from pymunk, NumPy and the C library's ``libm``, which differ in the
last bits between C libraries (and their CPU-dispatched variants), so the file also records the
float environment it was recorded on (:func:`fingerprint`): the bit-for-bit check runs where that
matches; everywhere, the end of every case must lie within ``TOLERANCE`` of the recording (a
10⁻¹² relative change of the follower's mass moves it by < 10⁻¹² m; a change of the physics by
far more), and the compiled core must be the Python reference bit for bit on the same machine
(``test_core.py``).

Record again (only when the physics is meant to change, never for a speed-up)::

    python -m tests.envs.golden --write
"""

from __future__ import annotations

import hashlib
import json
import platform
import struct
import sys
from pathlib import Path

import numpy as np

from sonarfollow.common.config import config_path
from sonarfollow.envs.sonar_follow import SonarFollowEnv

GOLDEN = Path(__file__).with_name("golden_trajectories.json")
STEPS = 300
FINGERPRINT_KEY = "_recorded_on"
TOLERANCE = 1e-9
"""How far from the recording an end pose [m, rad] or energy [J] may lie where the float
environment is not the recording's."""


def fingerprint() -> dict:
    """What the doubles of a rollout depend on besides the code: the machine, the C library
    (libm) and its FMA-dispatched variants, pymunk and NumPy."""
    import pymunk

    try:
        flags = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
    except OSError:
        flags = ""
    return {"machine": platform.machine(), "libc": "-".join(platform.libc_ver()), "fma": " fma" in flags,
            "pymunk": pymunk.version, "numpy": np.__version__}

_RAND = "configs/env/randomized.yaml"
CASES: dict[str, tuple[str | None, dict | None, str, int]] = {
    # name: (config path relative to the package, overrides, scenario, seed)
    **{f"nominal/{s}": (None, None, s, 100 + i) for i, s in enumerate(
        ["cruise", "s_curve", "stop_and_go", "sharp_turn", "speed_ramp", "absent_then_appearing",
         "leaving_cones", "room_patrol", "room_clutter"])},
    **{f"randomized/{s}": (_RAND, None, s, 200 + i) for i, s in enumerate(
        ["cruise", "s_curve", "stop_and_go", "room_patrol", "room_clutter", "leaving_cones"])},
    "fire_together/s_curve": (None, {"sonar": {"fire_together": True}}, "s_curve", 300),
    "fire_together/room_clutter": (None, {"sonar": {"fire_together": True}}, "room_clutter", 301),
    "delay/sharp_turn": (None, {"timing": {"actuation_delay_s": 0.03}}, "sharp_turn", 400),
    "coast_deadband/stop_and_go": (None, {"motor": {"zero_duty": "coast", "deadband_duty": 0.1}}, "stop_and_go", 500),
    # short episodes driven forward: truncations, collisions and resets inside the rollout
    "short_forward/stop_and_go": (None, {"episode": {"duration_s": 3.0}}, "stop_and_go", 600),
    "short_forward/randomized": (_RAND, {"episode": {"duration_s": 3.0}}, "s_curve", 601),
}
FORWARD = {"short_forward/stop_and_go", "short_forward/randomized"}
"""Cases whose random duties are biased forward ([0.8, 1]) so that some episodes collide."""


def _actions(seed: int, steps: int, low: float = -1.0) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    out, prev = [], (0.0, 0.0)
    for u, a in zip(rng.random(steps).tolist(), rng.uniform(low, 1.0, (steps, 2)).tolist()):
        if u < 0.15:
            a = prev  # held: the same duty pair again
        elif u < 0.25:
            a = (0.0, 0.0)
        elif u < 0.3:
            a = (a[0], 0.0)
        out.append(tuple(a))
        prev = out[-1]
    return out


def _pack(h, *values: float) -> None:
    h.update(struct.pack(f"<{len(values)}d", *values))


def _hash_info(h, info: dict) -> None:
    _pack(h, *info["follower_pose"], *info["leader_pose"], *info["follower_velocity"], *info["leader_velocity"],
          info["energy_j"], info["gap_m"], info["bearing_rad"], *info["echo_us"], info["t_s"],
          *(info["rewards"][k] for k in sorted(info["rewards"])))
    h.update(struct.pack("<2i4?", *info["ticks"], info["collision"], info["leader_visible"], *info["leader_echo"]))
    h.update(struct.pack("<?", info["leader_in_beam"]))


def rollout_digest(name: str, steps: int = STEPS) -> dict:
    """The digest of case ``name`` and a few readable figures of its end."""
    config, overrides, scenario, seed = CASES[name]
    if config is not None:
        config = str(config_path(config))
    env = SonarFollowEnv(config, overrides=overrides, scenario=scenario)
    h = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    h.update(obs.tobytes())
    _hash_info(h, info)
    resets = collisions = 0
    for a in _actions(seed, steps, 0.8 if name in FORWARD else -1.0):
        obs, r, term, trunc, info = env.step(np.array(a, dtype=np.float32))
        h.update(obs.tobytes())
        _pack(h, r)
        h.update(struct.pack("<2?", term, trunc))
        _hash_info(h, info)
        collisions += term
        if term or trunc:
            resets += 1
            obs, info = env.reset()
            h.update(obs.tobytes())
            _hash_info(h, info)
    return {"sha256": h.hexdigest(), "resets": resets, "collisions": collisions, "follower_pose": list(info["follower_pose"]),
            "energy_j": info["energy_j"]}


def record() -> dict:
    return {FINGERPRINT_KEY: fingerprint(), **{name: rollout_digest(name) for name in CASES}}


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python -m tests.envs.golden --write   (records golden_trajectories.json)")
    GOLDEN.write_text(json.dumps(record(), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
