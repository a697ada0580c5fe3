"""DC gear motor of one side of the skid-steer robot (SPEC §1, parameters estimated).

    i = (duty·V_batt − G·k_e·ω_wheel) / R_a,  |i| ≤ i_max
    τ_wheel_side = η·G·k_t·i
"""

from __future__ import annotations

from dataclasses import dataclass

from sonarfollow.envs.config import MotorConfig


@dataclass(frozen=True)
class DCMotor:
    battery_v: float
    """Supply voltage [V]."""
    torque_per_amp: float
    """η·G·k_t: wheel torque per ampere [N·m/A]."""
    emf_per_wheel_rad_s: float
    """G·k_e: back-EMF per wheel angular speed [V·s/rad]."""
    resistance_ohm: float
    current_limit_a: float

    @classmethod
    def from_config(cls, cfg: MotorConfig, gain: float = 1.0) -> "DCMotor":
        return cls(
            battery_v=cfg.battery_v,
            torque_per_amp=gain * cfg.efficiency * cfg.gear_ratio * cfg.torque_constant_nm_per_a,
            emf_per_wheel_rad_s=cfg.gear_ratio * cfg.back_emf_v_s_per_rad,
            resistance_ohm=cfg.resistance_ohm,
            current_limit_a=cfg.current_limit_a,
        )

    @property
    def no_load_speed_rad_s(self) -> float:
        """Wheel speed at full duty and no load [rad/s]."""
        return self.battery_v / self.emf_per_wheel_rad_s

    def current(self, duty: float, wheel_rad_s: float) -> tuple[float, bool]:
        """Armature current [A] and whether it is saturated at the driver's limit."""
        i = (duty * self.battery_v - self.emf_per_wheel_rad_s * wheel_rad_s) / self.resistance_ohm
        lim = self.current_limit_a
        if i > lim:
            return lim, True
        if i < -lim:
            return -lim, True
        return i, False

    def torque(self, duty: float, wheel_rad_s: float) -> tuple[float, float, float]:
        """Wheel torque of the side [N·m], its derivative in wheel speed, and the current."""
        i, saturated = self.current(duty, wheel_rad_s)
        d = 0.0 if saturated else -self.torque_per_amp * self.emf_per_wheel_rad_s / self.resistance_ohm
        return self.torque_per_amp * i, d, i

    def duty_for(self, wheel_rad_s: float, torque_nm: float = 0.0) -> float:
        """Steady-state inverse: the duty that holds ``wheel_rad_s`` against ``torque_nm``."""
        v = self.emf_per_wheel_rad_s * wheel_rad_s + self.resistance_ohm * torque_nm / self.torque_per_amp
        return max(-1.0, min(1.0, v / self.battery_v))
