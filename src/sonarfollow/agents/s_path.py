"""The analytic S-path follower of SPEC §3, the baseline every learned policy is measured against.

Each control period: triangulate the leader from the two latest ranges; place the goal the
safety distance behind it along the line of sight; plan the cubic Cartesian polynomial from the
robot's own pose (the origin of its frame) to the goal; drive the path's initial curvature at a
speed proportional to the remaining distance; turn (v, ω) into wheel speeds by the inverse
kinematics and into duties by the steady-state motor inverse. With no detection it follows
S-shaped search paths forward, alternating sides. One extension over SPEC §3, switchable off
(``single_echo_bearing_deg: 0``): when only one module echoes, the leader is taken to stand at
that range towards that module's side, instead of "no detection" — a flat rear face seen
obliquely otherwise makes the robot lose a leader right in front of it. All arithmetic is a handful of products and
one division per step, so it ports to fixed point on the Uno.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import Field

from sonarfollow.common.config import CONFIG_DIR, StrictModel, read_yaml, validate
from sonarfollow.contract import PWM_MAX, ObservationSpec, Timing
from sonarfollow.envs.config import EnvConfig
from sonarfollow.envs.motor import DCMotor
from sonarfollow.envs.robot import G, inverse_kinematics

DEFAULT_CONFIG = CONFIG_DIR / "agents" / "s_path.yaml"


class SPathConfig(StrictModel):
    speed_gain_per_s: float = Field(gt=0)
    max_speed_m_s: float = Field(gt=0)
    max_yaw_rate_rad_s: float = Field(gt=0)
    path_gain: float = Field(gt=0)
    bearing_margin_deg: float = Field(ge=0, le=45)
    hold_s: float = Field(ge=0)
    single_echo_bearing_deg: float = Field(ge=0, le=45)
    search_point_m: tuple[float, float]
    search_speed_m_s: Optional[float] = Field(default=None, ge=0)
    """Speed along the search path; None: the env's ``reward.search_speed_m_s``."""

    def safety_distance(self, env_cfg: EnvConfig) -> float:
        """d_safe is the task's (``reward.safety_distance_m``), not the controller's."""
        return env_cfg.reward.safety_distance_m

    def search_speed(self, env_cfg: EnvConfig) -> float:
        return env_cfg.reward.search_speed_m_s if self.search_speed_m_s is None else self.search_speed_m_s


def load_s_path_config(path: str | Path | None = None) -> SPathConfig:
    path = DEFAULT_CONFIG if path is None else Path(path)
    return validate(SPathConfig, read_yaml(path), str(path))


# -- geometry ----------------------------------------------------------------------------------
def triangulate(d_left_m: float, d_right_m: float, baseline_m: float) -> tuple[float, float] | None:
    """Leader position from two ranges by the cosine rule (SPEC §3).

    Returns ``(forward_m, lateral_m)`` relative to the midpoint of the baseline, lateral
    positive to the left, or ``None`` when the ranges form no valid triangle (a missing or
    non-finite range, |cos α| > 1, or a target not ahead of the baseline).
    """
    if baseline_m <= 0:
        raise ValueError(f"baseline_m must be positive, got {baseline_m}")
    if not (math.isfinite(d_left_m) and math.isfinite(d_right_m)) or d_left_m <= 0 or d_right_m <= 0:
        return None
    cos_a = (baseline_m**2 + d_left_m**2 - d_right_m**2) / (2 * baseline_m * d_left_m)
    if abs(cos_a) > 1.0:
        return None
    forward = d_left_m * math.sqrt(1.0 - cos_a * cos_a)
    if forward <= 0.0:
        return None
    lateral = (d_right_m**2 - d_left_m**2) / (2 * baseline_m)
    return forward, lateral


@dataclass(frozen=True)
class CubicPath:
    """x(s), y(s) of SPEC §3 from (x_i, y_i, θ_i) to (x_f, y_f, θ_f), s ∈ [0, 1]."""

    xi: float
    yi: float
    ti: float
    xf: float
    yf: float
    tf: float
    k: float

    @property
    def coeffs(self):
        ax = self.k * math.cos(self.tf) - 3 * self.xf
        ay = self.k * math.sin(self.tf) - 3 * self.yf
        bx = self.k * math.cos(self.ti) + 3 * self.xi
        by = self.k * math.sin(self.ti) + 3 * self.yi
        return ax, ay, bx, by

    def point(self, s: float) -> tuple[float, float]:
        ax, ay, bx, by = self.coeffs
        a, b = s * s * (s - 1), s * (s - 1) ** 2
        return (s**3 * self.xf - (s - 1) ** 3 * self.xi + ax * a + bx * b,
                s**3 * self.yf - (s - 1) ** 3 * self.yi + ay * a + by * b)

    def tangent(self, s: float) -> tuple[float, float]:
        ax, ay, bx, by = self.coeffs
        da, db = 3 * s * s - 2 * s, 3 * s * s - 4 * s + 1
        return (3 * s * s * self.xf - 3 * (s - 1) ** 2 * self.xi + ax * da + bx * db,
                3 * s * s * self.yf - 3 * (s - 1) ** 2 * self.yi + ay * da + by * db)

    def second(self, s: float) -> tuple[float, float]:
        ax, ay, bx, by = self.coeffs
        return (6 * s * self.xf - 6 * (s - 1) * self.xi + ax * (6 * s - 2) + bx * (6 * s - 4),
                6 * s * self.yf - 6 * (s - 1) * self.yi + ay * (6 * s - 2) + by * (6 * s - 4))

    def heading(self, s: float) -> float:
        dx, dy = self.tangent(s)
        return math.atan2(dy, dx)

    def curvature(self, s: float) -> float:
        dx, dy = self.tangent(s)
        ddx, ddy = self.second(s)
        return (dx * ddy - dy * ddx) / max((dx * dx + dy * dy) ** 1.5, 1e-12)


def curvature_at_start(xf: float, yf: float, tf: float, k: float) -> float:
    """κ(0) of the path from the origin facing +x: (6·y_f − 2k·sin θ_f) / k² (closed form)."""
    return (6.0 * yf - 2.0 * k * math.sin(tf)) / (k * k)


# -- kinematics ---------------------------------------------------------------------------------
def forward_kinematics(wl: float, wr: float, half_track_m: float, wheel_radius_m: float):
    return wheel_radius_m * (wl + wr) / 2, wheel_radius_m * (wr - wl) / (2 * half_track_m)


# -- the agent ----------------------------------------------------------------------------------
class SPathAgent:
    name = "s-path"

    def __init__(self, cfg: SPathConfig, env_cfg: EnvConfig):
        self.cfg = cfg
        self.max_range = env_cfg.sonar.max_range_m
        self.baseline = env_cfg.sonar.baseline_m
        self.half_cone = math.radians(env_cfg.sonar.cone_deg / 2 + cfg.bearing_margin_deg)
        self.dt = env_cfg.timing.control_period_s
        self.single_bearing = math.radians(cfg.single_echo_bearing_deg)
        rc = env_cfg.robot
        self.c, self.r = rc.half_track_m, rc.wheel_radius_m
        self.motor = DCMotor.from_config(env_cfg.motor)
        self.tau_roll = rc.mu_rolling * rc.mass_kg * G * rc.wheel_radius_m / 2  # per side
        self.d_safe = cfg.safety_distance(env_cfg)
        self.search_v = cfg.search_speed(env_cfg)
        spec = ObservationSpec.from_env(env_cfg)
        self._il, self._ir = spec.index("range_l_0"), spec.index("range_r_0")  # the latest reading pair
        self.reset()

    @classmethod
    def from_config(cls, env_cfg: EnvConfig, config: str | Path | None = None) -> "SPathAgent":
        return cls(load_s_path_config(config), env_cfg)

    def reset(self) -> None:
        self.last: tuple[float, float] | None = None
        self.since_seen = math.inf
        self.search: CubicPath | None = None
        self.search_s = 0.0
        self.search_side = 1.0

    def detect(self, obs: np.ndarray) -> tuple[float, float] | None:
        dl, dr = float(obs[self._il]), float(obs[self._ir])
        left, right = dl < 1.0, dr < 1.0
        if left != right and self.single_bearing > 0:
            # one echo only: the leader is at the edge of that module's cone
            d = (dl if left else dr) * self.max_range
            b = self.single_bearing if left else -self.single_bearing
            return d * math.cos(b), d * math.sin(b)
        if not (left and right):
            return None
        p = triangulate(dl * self.max_range, dr * self.max_range, self.baseline)
        if p is None or abs(math.atan2(p[1], p[0])) > self.half_cone:
            return None
        return p

    def plan(self, obs: np.ndarray) -> tuple[float, float]:
        """(v_x [m/s], ω [rad/s]) for one observation."""
        cfg = self.cfg
        p = self.detect(obs)
        if p is not None:
            self.last, self.since_seen, self.search = p, 0.0, None
        else:
            self.since_seen += self.dt
            if self.since_seen <= cfg.hold_s and self.last is not None:
                p = self.last
        if p is None:
            return self._search()
        fwd, lat = p
        d = math.hypot(fwd, lat)
        los = math.atan2(lat, fwd)
        pull = min(self.d_safe, d) / d
        xf, yf = fwd * (1 - pull), lat * (1 - pull)
        v = min(cfg.max_speed_m_s, cfg.speed_gain_per_s * max(0.0, d - self.d_safe))
        k = cfg.path_gain * max(math.hypot(xf, yf), 0.05)
        w = v * curvature_at_start(xf, yf, los, k)
        if v == 0.0:
            w = 2.0 * los  # stopped at d_safe: keep facing the leader
        return v, max(-cfg.max_yaw_rate_rad_s, min(cfg.max_yaw_rate_rad_s, w))

    def _search(self) -> tuple[float, float]:
        cfg = self.cfg
        if self.search is None or self.search_s >= 1.0:
            fx, side = cfg.search_point_m
            self.search = CubicPath(0, 0, 0, fx, self.search_side * side, 0.0, cfg.path_gain * math.hypot(fx, side))
            self.search_side = -self.search_side
            self.search_s = 0.0
        path, s, v = self.search, self.search_s, self.search_v
        dx, dy = path.tangent(s)
        self.search_s = s + v * self.dt / max(math.hypot(dx, dy), 1e-9)
        w = v * path.curvature(s)
        return v, max(-cfg.max_yaw_rate_rad_s, min(cfg.max_yaw_rate_rad_s, w))

    def duties(self, v: float, w: float) -> tuple[float, float]:
        wl, wr = inverse_kinematics(v, w, self.c, self.r)
        dl = self.motor.duty_for(wl, math.copysign(self.tau_roll, wl) if wl else 0.0)
        dr = self.motor.duty_for(wr, math.copysign(self.tau_roll, wr) if wr else 0.0)
        return dl, dr

    def act(self, obs: np.ndarray) -> np.ndarray:
        v, w = self.plan(obs)
        return self._duties_saturated(v, w)

    def _duties_saturated(self, v: float, w: float) -> np.ndarray:
        """Duties for (v, ω), scaled down together when a wheel would need more than full duty."""
        wl, wr = inverse_kinematics(v, w, self.c, self.r)
        raw = [self.motor.emf_per_wheel_rad_s * x / self.motor.battery_v for x in (wl, wr)]
        scale = max(1.0, max(abs(x) for x in raw))  # keep the turn ratio when saturating
        dl, dr = self.duties(v / scale, w / scale)
        return np.array([dl, dr], dtype=np.float32)


# -- integer S-path parameters -------------------------------------------------------------------------
SPATH_SUB = 4
"""The integer S-path triangulates in 1/4 mm (squares of 4 m ranges fit int32)."""


def spath_params(env_cfg, sp_cfg) -> dict[str, tuple[int, str]]:
    """The integer S-path controller's constants: name → (value, where it comes from)."""
    timing = Timing.from_env(env_cfg)
    rc, motor = env_cfg.robot, DCMotor.from_config(env_cfg.motor)
    mm = lambda x: int(round(x * 1000.0))  # noqa: E731
    q10 = lambda x: int(round(x * 1024.0))  # noqa: E731
    fx, fy = sp_cfg.search_point_m
    pwm_per_rad_s = PWM_MAX * motor.emf_per_wheel_rad_s / motor.battery_v
    tau_roll = rc.mu_rolling * rc.mass_kg * G * rc.wheel_radius_m / 2
    pwm_roll = PWM_MAX * motor.resistance_ohm * tau_roll / motor.torque_per_amp / motor.battery_v
    half_cone = math.radians(env_cfg.sonar.cone_deg / 2 + sp_cfg.bearing_margin_deg)
    single = math.radians(sp_cfg.single_echo_bearing_deg)
    p = {
        "BASELINE_MM": (mm(env_cfg.sonar.baseline_m), "sonar.baseline_m"),
        "SAFETY_MM": (mm(sp_cfg.safety_distance(env_cfg)), "reward.safety_distance_m (d_safe)"),
        "SPEED_GAIN_Q8": (int(round(sp_cfg.speed_gain_per_s * 256)), "speed_gain_per_s * 256"),
        "VMAX_MM_S": (mm(sp_cfg.max_speed_m_s), "max_speed_m_s"),
        "WMAX_MRAD_S": (mm(sp_cfg.max_yaw_rate_rad_s), "max_yaw_rate_rad_s"),
        "TAN_HALF_CONE_Q10": (q10(math.tan(half_cone)), "tan(sonar.cone_deg/2 + bearing_margin_deg) * 1024"),
        "SINGLE_COS_Q10": (q10(math.cos(single)), "cos(single_echo_bearing_deg) * 1024"),
        "SINGLE_SIN_Q10": (q10(math.sin(single)), "sin(single_echo_bearing_deg) * 1024"),
        "HOLD_PERIODS": (int(round(sp_cfg.hold_s / timing.control_period_s)), "hold_s / control period"),
        "SEARCH_X_MM": (mm(fx), "search_point_m[0]"),
        "SEARCH_Y_MM": (mm(fy), "search_point_m[1]"),
        "SEARCH_K_MM": (mm(sp_cfg.path_gain * math.hypot(fx, fy)), "path_gain * hypot(search_point_m)"),
        "SEARCH_V_MM_S": (mm(sp_cfg.search_speed(env_cfg)), "search_speed_m_s"),
        "PERIOD_MS": (timing.control_period_ms, "timing.control_period_s"),
        "HALF_TRACK_MM": (mm(rc.half_track_m), "robot.half_track_m"),
        "WHEEL_R_MM": (mm(rc.wheel_radius_m), "robot.wheel_radius_m"),
        "PWM_PER_RAD_S_Q8": (int(round(pwm_per_rad_s * 256)), "255 * G * k_e / V_batt * 256 (motor inverse)"),
        "PWM_ROLL": (int(round(pwm_roll)), "255 * R * tau_roll / (eta G k_t) / V_batt (rolling feed-forward)"),
        "SUB": (SPATH_SUB, "triangulation unit: 1/SUB mm"),
        "TICK_UM": (int(round(timing.echo_tick_us / timing.us_per_cm * 10 * 1000)), "mm per tick * 1000"),
    }
    if p["SEARCH_V_MM_S"][0] * p["PERIOD_MS"][0] >= 32768:
        raise ValueError("search_speed_m_s * control period too large for the integer S-path's Q16 step")
    return p
