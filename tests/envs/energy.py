"""An energy audit of the follower's drive, step by step, on the Python reference core.

Per physics step of ``h`` (generalised velocities q = (v_x, v_y, ω, Ω_L, Ω_R), masses
M = (m, m, I, J, J)), with q⁻, q⁺ the velocities at the step's start and end and λ the step's
friction impulses (the core's warm start after the step):

* kinetic energy: ΔKE = ½ Σ M (q⁺² − q⁻²), exactly;
* each friction contact j (traction, lateral, axle) does the work λ_j · u_j(q⁻ + q⁺)/2 (u_j its
  slip velocity, linear in q), and the drive on wheel s the rest of that wheel's impulse,
  ι_s = J (Ω⁺ − Ω⁻) − (its axle and traction impulses), doing ι_s · (Ω⁻ + Ω⁺)/2 — so that
  ΔKE = Σ friction works + Σ drive works holds as an identity of the step;
* the electrical side from the drive's currents at the step's start and end (trapezoid, as the
  core's own battery energy): armature heat Σ R i², the electromechanical power P_e = Σ E i,
  and the gearbox's loss from what a gearbox of efficiency η does: the wheels get η·P_e while
  the motor drives (P_e ≥ 0), and must give P_e/η while they drive the motor (P_e < 0).

Energy created = battery energy − (ΔKE + friction heat + armature heat + gearbox loss): zero for
a drive that conserves energy, up to the integrator's error in h.
"""

from __future__ import annotations

import dataclasses
import math

from sonarfollow.envs import robot


@dataclasses.dataclass
class Audit:
    battery_j: float = 0.0
    kinetic_start_j: float = 0.0
    kinetic_end_j: float = 0.0
    kinetic_max_j: float = 0.0
    friction_j: float = 0.0
    armature_j: float = 0.0
    gearbox_j: float = 0.0
    drive_work_j: float = 0.0
    """Work of the drive impulses on the wheels (the mechanical side of the identity)."""

    @property
    def created_j(self) -> float:
        return self.battery_j - (self.kinetic_end_j - self.kinetic_start_j + self.friction_j + self.armature_j
                                 + self.gearbox_j)

    @property
    def created_frac(self) -> float:
        """Energy created over the largest kinetic energy of the drive."""
        return self.created_j / self.kinetic_max_j


def _kinetic(p: robot.Params, q) -> float:
    vx, vy, w, wl, wr = q
    return 0.5 * (p.mass_kg * (vx * vx + vy * vy) + p.inertia * w * w + p.j_side * (wl * wl + wr * wr))


def _electric(p: robot.Params, dl: float, dr: float, wl: float, wr: float, eta: float):
    """(armature heat rate, gearbox loss rate) at one instant [W]."""
    d = p.drive
    il, ir, _, _, _, _ = d.currents(dl, dr, wl, wr)
    heat, loss = 0.0, 0.0
    for s, (i, w, duty) in enumerate(((il, wl, dl), (ir, wr, dr))):
        beta = 0.0 if (d.coast and duty == 0.0) else 1.0
        heat += d.resistance_ohm[s] * i * i
        pe = beta * d.emf[s] * w * i  # electromechanical power of the side's motor
        loss += pe - (eta * pe if pe >= 0.0 else pe / eta)
    return heat, loss


def audit(p: robot.Params, plan, h: float, q0=(0.0, 0.0, 0.0, 0.0, 0.0), eta: float = 0.8) -> Audit:
    """Drive the reference core through ``plan`` (a list of (duty_l, duty_r, steps)) from the
    velocities ``q0``; the body frame turns with the body between steps, as the world's does."""
    core = robot.PyCore(p)
    vx, vy, w, wl, wr = q0
    core.set_state(wl, wr, (0.0,) * 6)
    a = Audit(kinetic_start_j=_kinetic(p, q0))
    a.kinetic_max_j = a.kinetic_start_j
    c, ra, rb, r, j = p.c, p.a, p.b, p.r, p.j_side
    for dl, dr, steps in plan:
        core.hold(dl, dr, h)
        held = core._held
        for _ in range(steps):
            q_in = (vx, vy, w, wl, wr)
            heat0, loss0 = _electric(p, held.dl, held.dr, wl, wr, eta)
            vx, vy, w, e = core.step(vx, vy, w)
            wl, wr, lam = core.get_state()
            heat1, loss1 = _electric(p, held.dl, held.dr, wl, wr, eta)
            m = [0.5 * (x + y) for x, y in zip(q_in, (vx, vy, w, wl, wr))]
            slips = (m[0] - c * m[2] - r * m[3], m[0] + c * m[2] - r * m[4], m[1] - ra * m[2], m[1] + rb * m[2],
                     m[3], m[4])
            a.friction_j -= sum(li * u for li, u in zip(lam, slips))
            drive_l = j * (wl - q_in[3]) - (lam[4] - r * lam[0])
            drive_r = j * (wr - q_in[4]) - (lam[5] - r * lam[1])
            a.drive_work_j += drive_l * m[3] + drive_r * m[4]
            a.battery_j += e
            a.armature_j += 0.5 * h * (heat0 + heat1)
            a.gearbox_j += 0.5 * h * (loss0 + loss1)
            # the world turns the body frame with the body (pymunk: the angle from the new ω)
            ca, sa = math.cos(h * w), math.sin(h * w)
            vx, vy = ca * vx + sa * vy, -sa * vx + ca * vy
            a.kinetic_max_j = max(a.kinetic_max_j, _kinetic(p, (vx, vy, w, wl, wr)))
    a.kinetic_end_j = _kinetic(p, (vx, vy, w, wl, wr))
    return a


def top_speed_state(p: robot.Params, h: float, seconds: float = 3.0) -> tuple:
    """The generalised velocities (v_x, v_y, ω, Ω_L, Ω_R) after ``seconds`` at full duty from rest."""
    core = robot.PyCore(p)
    core.hold(1.0, 1.0, h)
    v = (0.0, 0.0, 0.0)
    for _ in range(int(seconds / h)):
        v = core.step(*v)[:3]
    wl, wr, _ = core.get_state()
    return (*v, wl, wr)
