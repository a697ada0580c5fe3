"""Calibration recipe: fit the drive and friction parameters of ``configs/env`` to logs of a
real robot (a step response and a spin test), by linear least squares on the model's own
equations (robot.py, motor.py).

What a user must log, per 60 ms control period, besides the PWM commands the telemetry already
carries: each side's **wheel speed** Ω [rad/s] (the Hercules kit has encoders on two of its
motors: one per side), the **battery voltage** at the driver [V] (a divider on an analog pin)
and, for the spin test, the **yaw rate** ω [rad/s] (a gyro, or an overhead video). The robot
stands on the floor it will drive on.

1. **Step response** (straight, both sides the same duty d, from rest, a few seconds each, for
   3–5 duties between 0.3 and 1): with the wheels rolling without slip each side obeys
   J_tot·dΩ/dt = (k/R)·(d·V_t − e·Ω) − τ_axle·sgn(Ω), J_tot = G²·J_rotor + 2·J_wheel + r²·m/2
   (k = η·G·k_t, e = G·k_e). Regressing dΩ/dt on (d·V_t, Ω, sgn Ω) gives
   b1 = k/(R·J_tot), b2 = k·e/(R·J_tot), b3 = τ_axle/J_tot: e = b2/b1 exactly, and with
   J_tot from the (weighed, measured) mass, wheel and armature inertia: R = η·e/(b1·J_tot)
   (k_t = k_e in SI) and τ_axle = b3·J_tot, whose part above rolling resistance μ_s·r·m·g/2 is
   the gearbox friction. The fit uses the ODE's exact solution over a period (duty and
   voltage held), so the 60 ms sampling costs nothing. Keep duties below the traction limit
   (no wheel spin) and the start current d·V/R below the driver's current limit.
2. **Spin test** (duties (−d, +d), 3 s each, for several d above the turning threshold): at
   steady spin the wheels roll (Ω = c·ω/r) and the lateral friction slides at its Coulomb
   value, 2·c·(τ − τ_axle)/r = μ_l·m·g·2ab/(a+b) with τ = (k/R)·(d·V_t − e·Ω): one μ_l per
   level, averaged.

``fit_step_response`` and ``fit_spin`` return the parameters; ``to_yaml`` writes them as a
partial env YAML. The fit is tested on logs the simulator itself produces (``simulate_log``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml

from sonarfollow.envs.config import EnvConfig
from sonarfollow.envs.robot import G


@dataclass(frozen=True)
class Log:
    """One test run, one row per control period."""

    t_s: np.ndarray
    duty: np.ndarray
    """(n, 2): left and right duty."""
    battery_v: np.ndarray
    wheel_rad_s: np.ndarray
    """(n, 2): left and right wheel speed."""
    yaw_rate_rad_s: np.ndarray

    def __post_init__(self):
        n = len(self.t_s)
        for name in ("duty", "wheel_rad_s"):
            if np.shape(getattr(self, name)) != (n, 2):
                raise ValueError(f"{name} must have shape ({n}, 2), got {np.shape(getattr(self, name))}")
        for name in ("battery_v", "yaw_rate_rad_s"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {np.shape(getattr(self, name))}")
        if n < 3 or not np.all(np.diff(self.t_s) > 0):
            raise ValueError("a log needs >= 3 rows with strictly increasing t_s")
        for name in ("t_s", "duty", "battery_v", "wheel_rad_s", "yaw_rate_rad_s"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} holds NaN or infinite values")


def total_inertia(cfg: EnvConfig) -> float:
    """J_tot of one side, straight driving without slip [kg·m²]."""
    rc, mc = cfg.robot, cfg.motor
    return mc.gear_ratio**2 * mc.rotor_inertia_kg_m2 + 2 * rc.wheel_inertia_kg_m2 + rc.wheel_radius_m**2 * rc.mass_kg / 2


def fit_step_response(logs: list[Log], cfg: EnvConfig) -> dict[str, float]:
    """Back-EMF constant, armature resistance and gearbox friction from straight step responses
    (``cfg`` gives the measured mass, geometry, gear ratio, efficiency and inertias)."""
    rows, rhs = [], []
    h = None
    for log in logs:
        dt = np.diff(log.t_s)
        if h is None:
            h = float(np.median(dt))
        if not np.allclose(dt, h, rtol=1e-3):
            raise ValueError("step-response logs must be sampled at one fixed period")
        for side in (0, 1):
            w = log.wheel_rad_s[:, side]
            # the linear ODE solved exactly over a period with duty and voltage held:
            # Ω₊ = α·Ω + β·d·V_t − γ·sgn(Ω₊), α = exp(−b2·h), β = b1·(1−α)/b2, γ = b3·(1−α)/b2
            d = log.duty[1:, side]
            moving = w[1:] > 1e-3
            rows.append(np.column_stack([w[:-1], d * log.battery_v[:-1], -np.sign(w[1:])])[moving])
            rhs.append(w[1:][moving])
    a, y = np.vstack(rows), np.concatenate(rhs)
    if len(y) < 6:
        raise ValueError("the step-response logs hold too few samples with the wheels turning")
    (alpha, beta, gamma), *_ = np.linalg.lstsq(a, y, rcond=None)
    if not 0.0 < alpha < 1.0 or beta <= 0:
        raise ValueError("the step response does not fit a DC motor (a decay factor outside (0, 1) or a "
                         "non-positive gain): check units and signs")
    b2 = -math.log(alpha) / h
    b1, b3 = beta * b2 / (1 - alpha), gamma * b2 / (1 - alpha)
    j = total_inertia(cfg)
    e = b2 / b1
    mc, rc = cfg.motor, cfg.robot
    rolling = rc.mu_rolling * rc.wheel_radius_m * rc.mass_kg * G / 2
    return {
        "back_emf_v_s_per_rad": float(e / mc.gear_ratio),
        "torque_constant_nm_per_a": float(e / mc.gear_ratio),
        "resistance_ohm": float(mc.efficiency * e / (b1 * j)),
        "gearbox_friction_nm": float(max(0.0, b3 * j - rolling)),
    }


def fit_spin(logs: list[Log], cfg: EnvConfig, motor: dict[str, float], settle_s: float = 2.0) -> dict[str, float]:
    """Lateral friction μ_l from steady in-place spins, with the drive from ``fit_step_response``."""
    rc, mc = cfg.robot, cfg.motor
    a, b, c, r = rc.cg_to_rear_axle_m, rc.cg_to_front_axle_m, rc.half_track_m, rc.wheel_radius_m
    k = mc.efficiency * mc.gear_ratio * motor["torque_constant_nm_per_a"]
    e = mc.gear_ratio * motor["back_emf_v_s_per_rad"]
    tau_axle = motor["gearbox_friction_nm"] + rc.mu_rolling * r * rc.mass_kg * G / 2
    mus = []
    for log in logs:
        steady = log.t_s >= log.t_s[0] + settle_s
        om = log.yaw_rate_rad_s[steady]
        if len(om) == 0 or np.mean(np.abs(om)) < 1e-2:
            continue  # below the turning threshold: no steady spin to read
        d = np.abs(log.duty[steady, 1])
        wheel = c * np.abs(om) / r
        tau = k * (d * log.battery_v[steady] - e * wheel) / motor["resistance_ohm"]
        mus.append(np.mean(2 * c * (tau - tau_axle) / r / (rc.mass_kg * G * 2 * a * b / (a + b))))
    if not mus:
        raise ValueError("no spin log reaches a steady spin: use duties above the turning threshold")
    return {"mu_lateral": float(np.mean(mus))}


def to_yaml(params: dict[str, float]) -> str:
    """The fitted parameters as a partial env YAML (``--env-config``)."""
    motor = {k: float(v) for k, v in params.items() if k != "mu_lateral"}
    out: dict = {"motor": motor}
    if "mu_lateral" in params:
        out["robot"] = {"mu_lateral": float(params["mu_lateral"])}
    return "# fitted by sonarfollow.telemetry.calibrate\n" + yaml.safe_dump(out, sort_keys=True)


def simulate_log(cfg: EnvConfig, duties: tuple[float, float], seconds: float, seed: int = 0) -> Log:
    """What the robot of ``cfg`` would log for a held duty pair (the recipe's test data)."""
    from sonarfollow.envs.world import World

    w = World(cfg, np.random.default_rng(seed), "cruise")
    w.place_leader(500.0, 500.0)
    w.scenario.v = 0.0
    rows = []
    t = 0.0
    drive = w.drive
    for _ in range(int(round(seconds / cfg.timing.control_period_s)) + 1):
        s = w.robot.state
        dl, dr = drive.effective_duty(duties[0]), drive.effective_duty(duties[1])
        vt = drive.currents(dl, dr, s.wl, s.wr)[4]
        rows.append((t, *duties, vt, s.wl, s.wr, w.body_velocity()[2]))
        w.step_period(*duties)
        t += cfg.timing.control_period_s
    arr = np.array(rows)
    return Log(arr[:, 0], arr[:, 1:3], arr[:, 3], arr[:, 4:6], arr[:, 6])


__all__ = ["Log", "fit_spin", "fit_step_response", "simulate_log", "to_yaml", "total_inertia"]
