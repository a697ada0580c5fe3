"""Skid-steer mobile robot (SPEC §1, §6): body, wheels with their own speeds, and Coulomb
friction at the velocity level.

State: the body velocity (v_x, v_y, ω) in its own frame (pymunk holds it between steps) and the
two sides' wheel speeds Ω_L, Ω_R [rad/s] (each side: 2 wheels + one motor's armature through
the gearbox, inertia J_s = 2·J_wheel + G²·J_rotor). Per physics step of h seconds:

1. The motor torques τ_s (``motor.Drive``) at the start of the step drive the wheels, with the
   back-EMF damping taken implicitly (J_eff = J_s + h·k_t·k_e/R), which is unconditionally
   stable for any h. Whether the gearbox is driven or back-driven (its efficiency η multiplies
   or divides the torque) is decided by the sign of i·Ω at the start of the step.
2. Friction is exact Coulomb friction, solved as impulses at the velocity level (no smoothing
   constant k_s, so no threshold that depends on one): each of six friction "contacts" gets the
   impulse that brings its slip velocity to zero at the end of the step, clipped to its
   Coulomb bound h·μ·N, by projected Gauss–Seidel sweeps warm-started from the last step's
   impulses (over-relaxed by ``SOR``). A contact whose bound suffices sticks exactly; one whose bound does not slides
   with the full kinetic force. The contacts (box friction, SPEC §1's independent longitudinal
   and lateral laws, wheels sharing a slip lumped):

   | contact            | slip velocity              | bound (force or torque)           |
   |--------------------|----------------------------|-----------------------------------|
   | traction left      | v_x − c·ω − r·Ω_L          | μ_t·(N_1 + N_2) = μ_t·m·g/2       |
   | traction right     | v_x + c·ω − r·Ω_R          | μ_t·m·g/2                         |
   | lateral rear (*)   | v_y − a·ω                  | μ_l·(N_1 + N_4) = μ_l·m·g·b/(a+b) |
   | lateral front      | v_y + b·ω                  | μ_l·m·g·a/(a+b)                   |
   | axle left, right   | Ω_s                        | τ_gearbox + μ_s·r·m·g/2           |

   (*) A rolling tyre does not hold sideways like a block: its lateral force grows with the
   slip angle (v_y/|v_x|) and saturates at μ_l·N at ``lateral_slip_angle_rad``. The lateral
   contacts are therefore soft while the wheels roll (a compliance ∝ their rolling speed, an
   implicit damper below saturation) and hard Coulomb at standstill: a moving robot veers with
   mismatched motors and turns at a small duty difference; a standing one has the threshold.

   So the wheels spin when the motors ask more than μ_t·N (traction limit, longitudinal slip);
   the body does not start to yaw until the drive moment c·(F_R − F_L) exceeds the lateral
   friction moment μ_l·m·g·2ab/(a+b) (= μ_l·m·g·a for a = b); a wheel does not turn until its
   motor overcomes gearbox stiction and rolling resistance.
3. The energy drawn from the battery over the step is the trapezoid of the battery's terminal
   power V_t·i_b at the start and the end of the step (signed: regeneration counts negative).

The step is :func:`substep`, a pure function of (params, state, body velocity, duties, h);
:class:`PyCore` steps it with its state (the readable reference), ``sonarfollow.envs._core.Core``
(``_core.c``) is the same step compiled — the same IEEE operations in the same order, so the
same results bit for bit (``tests/envs/test_core.py``); :class:`SkidSteer` holds the params and
one of the two for the world (:func:`make_core`; :mod:`sonarfollow.envs.core` chooses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from sonarfollow.envs import core
from sonarfollow.envs.config import RobotConfig
from sonarfollow.envs.motor import Drive

G = 9.81
SOR = 1.2
"""Over-relaxation of the Gauss–Seidel sweeps (projected SOR; converges for 0 < SOR < 2):
with 1.2, 2 sweeps drift as little from a converged solve as 4 plain ones (tests: < 5 mm after
6 s of random driving; 2 sweeps keep the env above 10,000 steps/s)."""
TOL2 = 1e-24
"""Squared velocity change of a sweep below which the friction solve has converged."""
BACK_DRIVE_MIN_RAD_S = 0.05
"""Wheel speed [rad/s] (2 mm/s at the wheel) below which a side counts as driven, not back-driven,
whatever the sign of i·Ω: a wheel held by stiction creeps at ±10⁻⁶…10⁻³ rad/s in the solve, and
the gearbox's η must not flip to 1/η with that creep (the power through it is nil there)."""


class Solver(NamedTuple):
    """The step's numerical constants, as the compiled core reads them (by these names)."""

    sor: float = SOR
    tol2: float = TOL2
    back_drive_min_rad_s: float = BACK_DRIVE_MIN_RAD_S


SOLVER = Solver()


def inverse_kinematics(v_m_s: float, w_rad_s: float, half_track_m: float, wheel_radius_m: float):
    """Side wheel speeds (ω_L, ω_R) [rad/s] for a body speed and yaw rate (SPEC §1, no slip)."""
    return ((v_m_s - half_track_m * w_rad_s) / wheel_radius_m,
            (v_m_s + half_track_m * w_rad_s) / wheel_radius_m)


@dataclass(frozen=True)
class Params:
    """Everything a physics step needs, fixed for an episode."""

    mass_kg: float
    inertia: float
    """Yaw inertia of the body [kg·m²]."""
    r: float
    c: float
    a: float
    b: float
    j_side: float
    """Spin inertia of one side's wheels and armature at the wheel shaft [kg·m²]."""
    traction_n: float
    """Traction bound of one side, μ_t·m·g/2 [N]."""
    lateral_rear_n: float
    lateral_front_n: float
    axle_nm: float
    """Coulomb torque bound of one side's axle: gearbox stiction + rolling resistance [N·m]."""
    slip_angle_rad: float
    """Slip angle at which a rolling tyre's lateral force reaches μ_l·N (0: pure Coulomb)."""
    iterations: int
    drive: Drive


class State(NamedTuple):
    wl: float = 0.0
    wr: float = 0.0
    impulses: tuple[float, float, float, float, float, float] = (0.0,) * 6
    """Last step's friction impulses (traction L, R, lateral rear, front, axle L, R): the warm start."""
    end: tuple | None = None
    """The drive's currents at the end of the last step and the :class:`Held` they were
    computed for: the next step's start currents when the duties are still held."""


def make_params(cfg: RobotConfig, drive: Drive, mass_scale: float = 1.0, friction_scale: float = 1.0,
                traction_scale: float = 1.0) -> Params:
    m = cfg.mass_kg * mass_scale
    a, b, r = cfg.cg_to_rear_axle_m, cfg.cg_to_front_axle_m, cfg.wheel_radius_m
    mg = m * G
    mu_l = cfg.mu_lateral * friction_scale
    mu_s = cfg.mu_rolling * friction_scale
    return Params(
        mass_kg=m, inertia=cfg.yaw_inertia_kg_m2 * mass_scale, r=r, c=cfg.half_track_m, a=a, b=b,
        j_side=2.0 * cfg.wheel_inertia_kg_m2 + drive.rotor_inertia_wheel_kg_m2,
        traction_n=cfg.mu_traction * traction_scale * mg / 2.0,
        lateral_rear_n=mu_l * mg * b / (a + b), lateral_front_n=mu_l * mg * a / (a + b),
        axle_nm=drive.gearbox_friction_nm + mu_s * r * mg / 2.0, slip_angle_rad=cfg.lateral_slip_angle_rad,
        iterations=cfg.friction_iterations, drive=drive)


class Held(NamedTuple):
    """What stays fixed while a duty pair is held: effective duties and the contacts' constants
    (computed once per control period, not per physics step)."""

    dl: float
    dr: float
    cl: float
    """−∂τ_L/∂Ω_L, the implicit back-EMF damping of the left side, driving [N·m·s/rad]."""
    cr: float
    cl_back: float
    """The same, back-driven (the torque per ampere over η instead of times η)."""
    cr_back: float
    sides: tuple
    """Per side, for (unsaturated, saturated, unsaturated back-driven) current: (J_eff, 1/J_eff,
    traction effective mass)."""
    bounds: tuple[float, float, float, float]
    """Impulse bounds: traction, lateral rear, lateral front, axle."""
    w_lb: float
    """1 / effective mass of the lateral rear contact."""
    w_lf: float


def hold(p: Params, duty_l: float, duty_r: float, h: float) -> Held:
    drive = p.drive
    dl, dr = drive.effective_duty(duty_l), drive.effective_duty(duty_r)
    cl, cr = drive.damping(dl, dr)
    cbl, cbr = drive.damping(dl, dr, back=True)
    im, ii = 1.0 / p.mass_kg, 1.0 / p.inertia
    base = im + p.c * p.c * ii
    j0, rr = p.j_side, p.r * p.r
    jl, jr, jbl, jbr = j0 + h * cl, j0 + h * cr, j0 + h * cbl, j0 + h * cbr
    sat = (j0, 1.0 / j0, 1.0 / (base + rr / j0))
    eff = lambda j: (j, 1.0 / j, 1.0 / (base + rr / j))  # noqa: E731
    return Held(dl, dr, cl, cr, cbl, cbr, ((eff(jl), sat, eff(jbl)), (eff(jr), sat, eff(jbr))),
                (h * p.traction_n, h * p.lateral_rear_n, h * p.lateral_front_n, h * p.axle_nm),
                im + p.a * p.a * ii, im + p.b * p.b * ii)


def substep(p: Params, k: Held, s: State, vx: float, vy: float, w: float, h: float):
    """One physics step of ``h`` seconds with the duties of ``k`` (:func:`hold`) held.

    Returns the body velocity (v_x, v_y, ω) at the end of the step, the new wheel state, the
    battery energy of the step [J] and the side currents (i_L, i_R) at its start [A].
    """
    drive = p.drive
    dl, dr = k.dl, k.dr
    wl, wr = s.wl, s.wr
    end = s.end
    if end is not None and end[0] is k:
        il, ir, sat_l, sat_r, vt, ib = end[1]
    else:
        il, ir, sat_l, sat_r, vt, ib = drive.currents(dl, dr, wl, wr)
    p_start = vt * ib
    # back-driven (i·Ω < 0: the wheels turn the motor against its current): torque / η
    back_l = il * wl < 0.0 and abs(wl) > BACK_DRIVE_MIN_RAD_S
    back_r = ir * wr < 0.0 and abs(wr) > BACK_DRIVE_MIN_RAD_S
    kl = drive.torque_per_amp_back[0] if back_l else drive.torque_per_amp[0]
    kr = drive.torque_per_amp_back[1] if back_r else drive.torque_per_amp[1]
    cl = k.cl_back if back_l else k.cl
    cr = k.cr_back if back_r else k.cr
    jl, ijl, m_tl = k.sides[0][1 if sat_l else (2 if back_l else 0)]
    jr, ijr, m_tr = k.sides[1][1 if sat_r else (2 if back_r else 0)]
    # the drive torque with its damping part implicit: J_eff·Ω⁺ = J·Ω + h·τ(Ω) + h·c·Ω
    j0 = p.j_side
    wl = (j0 * wl + h * (kl * il + (0.0 if sat_l else cl * wl))) * ijl
    wr = (j0 * wr + h * (kr * ir + (0.0 if sat_r else cr * wr))) * ijr
    im, ii = 1.0 / p.mass_kg, 1.0 / p.inertia
    c, a, b, r = p.c, p.a, p.b, p.r
    # a rolling tyre: the lateral force grows with the slip angle v_y/|v_x| and saturates at
    # μ_l·N, F = −μ_l·N·v_y/(|v_x|·α) — a soft constraint s⁺ = −γ·λ, γ = |v_x|·α/(h·μ_l·N),
    # with |v_x| the mean longitudinal speed of the pair of wheels; standing, γ = 0 (Coulomb)
    bt, blb, blf, bax = k.bounds
    alpha = p.slip_angle_rad
    if alpha > 0.0:
        roll = 0.5 * (abs(vx - c * w) + abs(vx + c * w)) * alpha
        g_lb, g_lf = roll / blb, roll / blf
    else:
        g_lb = g_lf = 0.0
    m_lb, m_lf = 1.0 / (k.w_lb + g_lb), 1.0 / (k.w_lf + g_lf)
    # warm start: the last step's impulses (within the bounds: they are fixed per episode)
    l0, l1, l2, l3, l4, l5 = s.impulses
    vx += im * (l0 + l1)
    vy += im * (l2 + l3)
    w += ii * (c * (l1 - l0) - a * l2 + b * l3)
    wl += ijl * (l4 - r * l0)
    wr += ijr * (l5 - r * l1)
    tol2 = TOL2
    # constants of the sweep, multiplied out once
    cii, aii, bii, rjl, rjr = c * ii, a * ii, b * ii, r * ijl, r * ijr
    sjl, sjr, stl, str_, slb, slf = SOR * jl, SOR * jr, SOR * m_tl, SOR * m_tr, SOR * m_lb, SOR * m_lf
    for _ in range(p.iterations):
        v0x, v0y, w0, wl0, wr0 = vx, vy, w, wl, wr
        n = l4 - sjl * wl  # axle left: Ω_L → 0
        n = bax if n > bax else (-bax if n < -bax else n)
        d = n - l4
        wl += ijl * d
        l4 = n
        n = l5 - sjr * wr  # axle right
        n = bax if n > bax else (-bax if n < -bax else n)
        d = n - l5
        wr += ijr * d
        l5 = n
        n = l0 - stl * (vx - c * w - r * wl)  # traction left
        n = bt if n > bt else (-bt if n < -bt else n)
        d = n - l0
        l0 = n
        vx += im * d
        w -= cii * d
        wl -= rjl * d
        n = l1 - str_ * (vx + c * w - r * wr)  # traction right
        n = bt if n > bt else (-bt if n < -bt else n)
        d = n - l1
        l1 = n
        vx += im * d
        w += cii * d
        wr -= rjr * d
        n = l2 - slb * (vy - a * w + g_lb * l2)  # lateral rear
        n = blb if n > blb else (-blb if n < -blb else n)
        d = n - l2
        l2 = n
        vy += im * d
        w -= aii * d
        n = l3 - slf * (vy + b * w + g_lf * l3)  # lateral front
        n = blf if n > blf else (-blf if n < -blf else n)
        d = n - l3
        l3 = n
        vy += im * d
        w += bii * d
        dx, dy, dw, dl_, dr_ = vx - v0x, vy - v0y, w - w0, wl - wl0, wr - wr0
        if dx * dx + dy * dy + dw * dw + dl_ * dl_ + dr_ * dr_ <= tol2:  # converged: nothing moved
            break
    cur = drive.currents(dl, dr, wl, wr)
    energy = 0.5 * h * (p_start + cur[4] * cur[5])
    return (vx, vy, w), State(wl, wr, (l0, l1, l2, l3, l4, l5), (k, cur)), energy, (il, ir)


class PyCore:
    """The follower's physics step with its state, in Python: the reference that the compiled
    core (``_core.c``) transcribes, with the same interface.

    ``hold(duty_l, duty_r, h)`` fixes the duty pair (a new :class:`Held`); ``step(vx, vy, w)``
    is :func:`substep` in the body frame and returns ``(vx, vy, w, energy_j)``;
    ``step_world(vel_x, vel_y, angle, w)`` takes the body's world-frame velocity and angle and
    returns the force and torque that bring it to the step's end velocity over ``h``, and the
    energy: ``(force_x, force_y, torque, energy_j)`` (what the world writes to pymunk).
    """

    def __init__(self, params: Params):
        self.params = params
        self._state = State()
        self._held: Held | None = None
        self._h = 0.0

    def hold(self, duty_l: float, duty_r: float, h: float) -> None:
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"hold: h must be positive and finite, got {h!r}")
        self._held, self._h = hold(self.params, duty_l, duty_r, h), h

    def step(self, vx: float, vy: float, w: float) -> tuple[float, float, float, float]:
        if self._held is None:
            raise RuntimeError("PyCore: hold(duty_l, duty_r, h) a duty pair before stepping")
        (vx, vy, w), self._state, energy, _ = substep(self.params, self._held, self._state, vx, vy, w, self._h)
        return vx, vy, w, energy

    def step_world(self, vel_x: float, vel_y: float, angle: float, w: float) -> tuple[float, float, float, float]:
        ca, sa = math.cos(angle), math.sin(angle)
        vx, vy = ca * vel_x + sa * vel_y, -sa * vel_x + ca * vel_y
        nx, ny, nw, energy = self.step(vx, vy, w)
        d1, d2 = nx - vx, ny - vy
        h = self._h
        m_over_h, i_over_h = self.params.mass_kg / h, self.params.inertia / h
        return m_over_h * (ca * d1 - sa * d2), m_over_h * (sa * d1 + ca * d2), i_over_h * (nw - w), energy

    def get_state(self) -> tuple[float, float, tuple]:
        s = self._state
        return s.wl, s.wr, tuple(s.impulses)

    def set_state(self, wl: float, wr: float, impulses) -> None:
        self._state = State(float(wl), float(wr), tuple(float(x) for x in impulses))


def make_compiled_core(params: Params):
    """The compiled ``Core`` for ``params``: it reads them, and their drive, by field name."""
    return core.compiled.Core(params, SOLVER)


def make_core(params: Params):
    """A fresh core (zero wheel state, no duty held) for ``params``: compiled or the reference
    (:func:`sonarfollow.envs.core.choice`)."""
    if core.choice() == "compiled":
        return make_compiled_core(params)
    return PyCore(params)


class SkidSteer:
    """The follower's dynamics for the world: params plus a core (:func:`make_core`) that holds
    the wheel state; no pymunk here."""

    def __init__(self, cfg: RobotConfig, drive: Drive, mass_scale: float = 1.0, friction_scale: float = 1.0,
                 traction_scale: float = 1.0):
        self.params = make_params(cfg, drive, mass_scale, friction_scale, traction_scale)
        self.mass_kg = self.params.mass_kg
        self.inertia = self.params.inertia
        self.r, self.c = self.params.r, self.params.c
        self.drive = drive
        self.core = make_core(self.params)
        self._held_key: tuple | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "core": self.core.get_state()}  # the core as its wheel state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.core = make_core(self.params)
        if self._held_key is not None:
            self.core.hold(*self._held_key)
        self.core.set_state(*state["core"])  # the end currents are recomputed: the same values

    @property
    def state(self) -> State:
        """The wheel speeds and the friction solve's warm start (``end`` is not exposed: the
        core recomputes it, to the same values, after a write)."""
        wl, wr, impulses = self.core.get_state()
        return State(wl, wr, impulses)

    @state.setter
    def state(self, s: State) -> None:
        self.core.set_state(s.wl, s.wr, s.impulses)

    def wheel_speeds(self, vx: float, w: float) -> tuple[float, float]:
        """Side wheel speeds [rad/s] that roll without slip at body speed and yaw rate."""
        return inverse_kinematics(vx, w, self.c, self.r)

    def hold(self, duty_l: float, duty_r: float, h: float) -> None:
        """Hold a duty pair from the next step on (kept, with its constants, while it repeats)."""
        key = (duty_l, duty_r, h)
        if key != self._held_key:
            self.core.hold(duty_l, duty_r, h)
            self._held_key = key

    def hold_fresh(self, duty_l: float, duty_r: float, h: float) -> None:
        """Hold a duty pair anew (what each control period does; the same motion as :meth:`hold`)."""
        self.core.hold(duty_l, duty_r, h)
        self._held_key = (duty_l, duty_r, h)

    def held_as(self, duty_l: float, duty_r: float, h: float) -> None:
        """Record the pair the core holds after a compiled loop held it (``_core.Leader.run``):
        what :meth:`hold_fresh` records, without holding again."""
        self._held_key = (duty_l, duty_r, h)

    def step(self, vx: float, vy: float, w: float, duty_l: float, duty_r: float, h: float):
        """Advance the wheel state; returns the end-of-step body velocity and the step's energy [J]."""
        self.hold(duty_l, duty_r, h)
        vx, vy, w, energy = self.core.step(vx, vy, w)
        return (vx, vy, w), energy
