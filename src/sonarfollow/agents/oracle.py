"""The privileged follower: the S-path controller's path and speed law fed the leader's true pose
and speed instead of two sonar ranges — the same robot, motors and duty limits. It is not a
controller the Uno could run; it bounds what any follower of this robot can reach, so the
report shows how much of the gap between the baseline and that bound a policy closes."""

from __future__ import annotations

import math

import numpy as np

from sonarfollow.agents.s_path import SPathAgent, curvature_at_start, load_s_path_config
from sonarfollow.envs.config import EnvConfig


class OracleAgent(SPathAgent):
    name = "oracle"

    def __init__(self, env_cfg: EnvConfig, speed_gain_per_s: float = 3.0):
        super().__init__(load_s_path_config(), env_cfg)
        self.mount_x = env_cfg.sonar.mount_x_m
        self.half_len = env_cfg.leader.length_m / 2
        self.k_v = speed_gain_per_s
        self.v_max = self.motor.no_load_speed_rad_s * env_cfg.robot.wheel_radius_m  # the robot's top speed
        self._truth: dict | None = None

    @classmethod
    def from_config(cls, env_cfg: EnvConfig, **kw) -> "OracleAgent":
        return cls(env_cfg, **kw)

    def observe(self, info: dict) -> None:
        self._truth = info

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self._truth is None:
            raise RuntimeError("the oracle needs observe(info) before act() (run it through the evaluation suite)")
        fx, fy, fth = self._truth["follower_pose"]
        lx, ly, lth = self._truth["leader_pose"]
        lvx, lvy, _ = self._truth["leader_velocity"]
        c, s = math.cos(fth), math.sin(fth)
        # the middle of the leader's rear face, seen from the middle of the sonar baseline
        rx, ry = lx - self.half_len * math.cos(lth) - (fx + self.mount_x * c), ly - self.half_len * math.sin(lth) - (fy + self.mount_x * s)
        fwd, lat = c * rx + s * ry, -s * rx + c * ry
        d = math.hypot(fwd, lat)
        los = math.atan2(lat, fwd)
        v_lead = max(0.0, c * lvx + s * lvy)  # the leader's speed along the follower's heading
        gap = self._truth["gap_m"]  # the quantity the task asks to hold at d_safe
        v = min(self.v_max, max(0.0, v_lead + self.k_v * (gap - self.d_safe)))
        pull = min(self.d_safe, d) / max(d, 1e-9)
        xf, yf = fwd * (1 - pull), lat * (1 - pull)
        k = self.cfg.path_gain * max(math.hypot(xf, yf), 0.05)
        w = v * curvature_at_start(xf, yf, los, k) if v > 0.05 else 2.0 * los
        w = max(-self.cfg.max_yaw_rate_rad_s, min(self.cfg.max_yaw_rate_rad_s, w))
        return self._duties_saturated(v, w)
