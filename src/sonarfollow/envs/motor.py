"""The drive of each side: battery, motor driver and geared DC motor (SPEC §1 and §6, parameters
estimated; see ``configs/env/default.yaml``).

Per side s (0 left, 1 right), with wheel speed Ω_s and the duty d_s after the driver's dead-band:

    E_s = g_s·G·k_e·Ω_s                                  back-EMF (g_s: the side's constant scale)
    i_s = (d_s·V_t − β_s·E_s) / R_s,   |i_s| ≤ i_max     β = 0 when coasting at zero duty, else 1
    V_t = V_oc − R_b·i_b,  i_b = Σ d_s·i_s               battery terminal voltage (sag)
    τ_s = η·g_s·G·k_t·i_s    while i_s·Ω_s ≥ 0           wheel torque of the side: the motor drives
    τ_s = g_s·G·k_t·i_s / η  while i_s·Ω_s < 0           the wheels drive the motor (braking)

The gearbox loses (1 − η) of the power through it in either direction: driving, the wheels get η
of the motor's mechanical power; back-driven (braking, or the wheels turned against the
current), the motor gets η of what the wheels give, so the wheels must give 1/η of it.

While driving (d ≠ 0) the bridge switches between the supply and a short (slow decay), so
the averaged motor voltage is d·V_t and the back-EMF acts all the time. At zero duty (or below
the dead-band) the driver either keeps shorting the motor — ``brake``: i = −E/R brakes the
robot — or disables the bridge — ``coast``: the motor floats, β = 0, no current. The battery
supplies Σ d_s·i_s (negative: regeneration into the pack). V_t is solved in
closed form from the two linear current equations before the current limit applies.

The current limit acts while a side is driven (d ≠ 0): the driver then chops to hold i_max, so
that side's motor sees R_s·i_s + β·E_s, and the battery supplies that times i_s (not d·V_t·i_s:
the chopping lowers the duty). V_t then solves a quadratic (the saturated sides draw a fixed
power, the others a current linear in V_t). Where holding i_max would take a motor voltage of the
other sign than the duty (full reverse at more than ~83 % of the no-load speed), the chopper can
only short the motor: i = −E/R. A shorted motor at zero duty (brake) is not limited either: its
current −E/R flows through the low side, not through the driver's sense resistor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sonarfollow.envs.config import MotorConfig


@dataclass(frozen=True)
class DCMotor:
    """One side's motor seen by a controller: no sag, no dead-band, brake at zero duty."""

    battery_v: float
    """Supply voltage [V]."""
    torque_per_amp: float
    """η·G·k_t: wheel torque per ampere [N·m/A]."""
    emf_per_wheel_rad_s: float
    """G·k_e: back-EMF per wheel angular speed [V·s/rad]."""
    resistance_ohm: float
    current_limit_a: float

    @classmethod
    def from_config(cls, cfg: MotorConfig, gain: float = 1.0, side: int | None = None) -> "DCMotor":
        k = cfg.side_constant_scale[side] if side is not None else 1.0
        rs = cfg.side_resistance_scale[side] if side is not None else 1.0
        return cls(
            battery_v=cfg.battery_v,
            torque_per_amp=gain * k * cfg.efficiency * cfg.gear_ratio * cfg.torque_constant_nm_per_a,
            emf_per_wheel_rad_s=k * cfg.gear_ratio * cfg.back_emf_v_s_per_rad,
            resistance_ohm=rs * cfg.resistance_ohm,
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

    def duty_for(self, wheel_rad_s: float, torque_nm: float = 0.0) -> float:
        """Steady-state inverse: the duty that holds ``wheel_rad_s`` against ``torque_nm``."""
        v = self.emf_per_wheel_rad_s * wheel_rad_s + self.resistance_ohm * torque_nm / self.torque_per_amp
        return max(-1.0, min(1.0, v / self.battery_v))


@dataclass(frozen=True)
class Drive:
    """Both sides' drive with their shared battery: what one physics step needs."""

    battery_v: float
    """Open-circuit pack voltage V_oc [V]."""
    battery_r_ohm: float
    torque_per_amp: tuple[float, float]
    """η·g_s·G·k_t per side [N·m/A]: the motor drives the wheels (i·Ω ≥ 0)."""
    torque_per_amp_back: tuple[float, float]
    """g_s·G·k_t/η per side [N·m/A]: the wheels drive the motor (i·Ω < 0)."""
    emf: tuple[float, float]
    """g_s·G·k_e per side [V·s/rad]."""
    resistance_ohm: tuple[float, float]
    current_limit_a: float
    deadband_duty: float
    coast: bool
    gearbox_friction_nm: float
    rotor_inertia_wheel_kg_m2: float
    """G²·J_rotor: one motor's armature inertia seen at the wheel shaft."""

    @classmethod
    def from_config(cls, cfg: MotorConfig, *, battery_v: float | None = None, battery_r_ohm: float | None = None,
                    constant_scale: tuple[float, float] | None = None,
                    resistance_scale: tuple[float, float] | None = None, deadband_duty: float | None = None,
                    coast: bool | None = None, gearbox_scale: float = 1.0, rotor_scale: float = 1.0) -> "Drive":
        """The configured drive; keyword arguments replace what an episode randomised."""
        k = constant_scale or cfg.side_constant_scale
        rs = resistance_scale or cfg.side_resistance_scale
        g = cfg.gear_ratio
        return cls(
            battery_v=cfg.battery_v if battery_v is None else battery_v,
            battery_r_ohm=cfg.battery_internal_resistance_ohm if battery_r_ohm is None else battery_r_ohm,
            torque_per_amp=tuple(ks * cfg.efficiency * g * cfg.torque_constant_nm_per_a for ks in k),
            torque_per_amp_back=tuple(ks * g * cfg.torque_constant_nm_per_a / cfg.efficiency for ks in k),
            emf=tuple(ks * g * cfg.back_emf_v_s_per_rad for ks in k),
            resistance_ohm=tuple(r * cfg.resistance_ohm for r in rs),
            current_limit_a=cfg.current_limit_a,
            deadband_duty=cfg.deadband_duty if deadband_duty is None else deadband_duty,
            coast=(cfg.zero_duty == "coast") if coast is None else coast,
            gearbox_friction_nm=cfg.gearbox_friction_nm * gearbox_scale,
            rotor_inertia_wheel_kg_m2=cfg.rotor_inertia_kg_m2 * rotor_scale * g * g,
        )

    def effective_duty(self, duty: float) -> float:
        return 0.0 if -self.deadband_duty < duty < self.deadband_duty else duty

    def currents(self, dl: float, dr: float, wl: float, wr: float):
        """Side currents (i_L, i_R) [A], saturation flags, and the battery's terminal voltage
        [V] and current [A] at wheel speeds (wl, wr), for duties already past the dead-band."""
        (rl, rr), (el, er) = self.resistance_ohm, self.emf
        if self.coast:
            el, er = (el * wl if dl else 0.0), (er * wr if dr else 0.0)
        else:
            el, er = el * wl, er * wr
        a = dl * dl / rl + dr * dr / rr
        b = dl * el / rl + dr * er / rr
        vt = (self.battery_v + self.battery_r_ohm * b) / (1.0 + self.battery_r_ohm * a)
        il = (dl * vt - el) / rl
        ir = (dr * vt - er) / rr
        lim = self.current_limit_a
        sl = (il > lim or il < -lim) and dl != 0.0
        sr = (ir > lim or ir < -lim) and dr != 0.0
        if not (sl or sr):
            return il, ir, sl, sr, vt, dl * il + dr * ir
        # The driver chops a side past the limit down to ±i_max: that side's motor sees R·i + E
        # and draws (R·i + E)·i, so V_t solves q·V_t² − p·V_t + R_b·P_sat = 0 with the free
        # sides' currents (d·V_t − E)/R. A side that would need a motor voltage of the other sign
        # than its duty (plugging fast: |E| > R·i_max) cannot be chopped to the limit: it is
        # shorted, i = −E/R, and draws nothing. Holding a side raises V_t, which may push the
        # other past the limit: solved again then (at most once per side).
        short_l = short_r = False
        for _ in range(3):
            p_sat, a, b = 0.0, 0.0, 0.0
            if sl:
                il = max(-lim, min(lim, il))
                vm = rl * il + el
                if vm * dl < 0.0:
                    sl, short_l, il = False, True, -el / rl
                else:
                    p_sat = vm * il
            elif not short_l:
                a, b = dl * dl / rl, dl * el / rl
            if sr:
                ir = max(-lim, min(lim, ir))
                vm = rr * ir + er
                if vm * dr < 0.0:
                    sr, short_r, ir = False, True, -er / rr
                else:
                    p_sat = p_sat + vm * ir
            elif not short_r:
                a, b = a + dr * dr / rr, b + dr * er / rr
            q = 1.0 + self.battery_r_ohm * a
            p = self.battery_v + self.battery_r_ohm * b
            disc = p * p - 4.0 * q * self.battery_r_ohm * p_sat
            vt = (p + math.sqrt(disc if disc > 0.0 else 0.0)) / (2.0 * q)
            free_l, free_r = not (sl or short_l), not (sr or short_r)
            if free_l:
                il = (dl * vt - el) / rl
            if free_r:
                ir = (dr * vt - er) / rr
            new_l = free_l and (il > lim or il < -lim) and dl != 0.0
            new_r = free_r and (ir > lim or ir < -lim) and dr != 0.0
            if not (new_l or new_r):
                break
            sl, sr = sl or new_l, sr or new_r
        ib = p_sat / vt + (dl * il if free_l else 0.0) + (dr * ir if free_r else 0.0)
        return il, ir, sl, sr, vt, ib

    def damping(self, dl: float, dr: float, back: bool = False) -> tuple[float, float]:
        """−∂τ_s/∂Ω_s per side (unsaturated, battery coupling neglected) [N·m·s/rad], driving
        or (``back``) back-driven."""
        bl, br = ((1.0 if dl else 0.0), (1.0 if dr else 0.0)) if self.coast else (1.0, 1.0)
        (kl, kr) = self.torque_per_amp_back if back else self.torque_per_amp
        (el, er), (rl, rr) = self.emf, self.resistance_ohm
        return kl * bl * el / rl, kr * br * er / rr
