"""The simulated world: a pymunk space with the skid-steer follower, the scripted leader, the two
sonars and optional walls and obstacles. Plain Python — no Gymnasium here; the env, the
controller tests, the evaluation suite and the firmware-in-the-loop harness all drive this.

One call of :meth:`World.step_period` is one control period: the action (left/right duty) is held,
the left sonar fires at the start of the period and the right one half a period later (SPEC §2:
fired in turn), and the period's two readings come back with what happened.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pymunk

from sonarfollow.envs.config import EnvConfig
from sonarfollow.envs.motor import Drive
from sonarfollow.envs.robot import Params, PyCore, SkidSteer
from sonarfollow.envs.scenarios import LEADER_ACCEL_M_S2, make_scenario
from sonarfollow.envs.sonar import (FOLLOWER_CATEGORY, LEADER, NO_ECHO, RAY_FILTER, SonarPair, SonarSignal,
                                    faces_of_box, faces_of_polygon)

# pymunk's Body setters through their properties: the same call without the per-instance
# __setattr__ hook pymunk's bodies add for type checkers (a Python frame per write)
_GET_VELOCITY = pymunk.Body.velocity.fget
_GET_POSITION = pymunk.Body.position.fget
_SET_VELOCITY = pymunk.Body.velocity.fset
_SET_ANGULAR_VELOCITY = pymunk.Body.angular_velocity.fset
_SET_FORCE = pymunk.Body.force.fset
_SET_TORQUE = pymunk.Body.torque.fset
_GET_ANGLE = pymunk.Body.angle.fget
_GET_ANGULAR_VELOCITY = pymunk.Body.angular_velocity.fget


def _chipmunk_accessors() -> tuple[int, ...] | None:
    """Addresses of the Chipmunk functions behind pymunk's Body velocity, angle, angular
    velocity, force and torque properties (what they call through cffi), for the compiled
    core's ``bind``; None if this pymunk does not expose them."""
    try:
        from pymunk._chipmunk_cffi import ffi, lib

        return tuple(int(ffi.cast("uintptr_t", ffi.addressof(lib, name))) for name in (
            "cpBodyGetVelocity", "cpBodyGetAngle", "cpBodyGetAngularVelocity", "cpBodySetForce", "cpBodySetTorque"))
    except (ImportError, AttributeError, TypeError):
        return None


_ACCESSORS = _chipmunk_accessors()


def _chipmunk_loop_functions() -> tuple[int, ...] | None:
    """Addresses of cpSpaceStep and the leader's accessors (cpBodyGetAngle, cpBodyGetPosition,
    cpBodySetVelocity, cpBodySetAngularVelocity), then cpSpaceSegmentQueryFirst (the sonar's
    shadow test), for the compiled period; None if this pymunk does not expose them."""
    try:
        from pymunk._chipmunk_cffi import ffi, lib

        return tuple(int(ffi.cast("uintptr_t", ffi.addressof(lib, name))) for name in (
            "cpSpaceStep", "cpBodyGetAngle", "cpBodyGetPosition", "cpBodySetVelocity", "cpBodySetAngularVelocity",
            "cpSpaceSegmentQueryFirst"))
    except (ImportError, AttributeError, TypeError):
        return None


_LOOP_FUNCTIONS = _chipmunk_loop_functions()


def _compiled_leader(core, space: pymunk.Space, lead: pymunk.Body, scenario, h: float):
    """The compiled substep loop (``_core.Leader``: the leader's drive, the follower's step and
    cpSpaceStep in one call) for a world whose follower core is compiled and bound; None for
    the Python reference (or a pymunk without cffi addresses), which steps in Python."""
    if not hasattr(core, "bind") or _ACCESSORS is None or _LOOP_FUNCTIONS is None:
        return None
    from pymunk._chipmunk_cffi import ffi

    from sonarfollow.envs.core import compiled

    spec = scenario.compiled()
    kind, params = spec if spec is not None else ("callback", ())
    step, *accessors, _query = _LOOP_FUNCTIONS
    addresses = (int(ffi.cast("uintptr_t", lead._body)), int(ffi.cast("uintptr_t", space._space)), step, *accessors)
    return compiled.Leader(lead, space, addresses, h, LEADER_ACCEL_M_S2, kind, params, scenario.command,
                           scenario.uses_pose)


def _bind_body(core, body: pymunk.Body):
    """The step of the follower's physics as one call returning the step's energy [J]: the
    compiled core reading and writing the cpBody itself, or ``core.step_world`` between
    pymunk's property accessors (the Python reference, or a pymunk without cffi addresses)."""
    if hasattr(core, "bind") and _ACCESSORS is not None:
        from pymunk._chipmunk_cffi import ffi

        core.bind(body, int(ffi.cast("uintptr_t", body._body)), *_ACCESSORS)
        return core.step_body
    step_world = core.step_world

    def step_body() -> float:
        v = _GET_VELOCITY(body)
        fx, fy, torque, energy = step_world(v.x, v.y, _GET_ANGLE(body), _GET_ANGULAR_VELOCITY(body))
        _SET_FORCE(body, (fx, fy))
        _SET_TORQUE(body, torque)
        return energy

    return step_body

FOLLOWER_TYPE = 1
LEADER_TYPE = 2
OBSTACLE_TYPE = 3


@dataclass(frozen=True)
class PeriodResult:
    ticks: tuple[int, int]
    """The period's (left, right) sonar readings, in echo ticks (0 = no echo)."""
    collided: bool
    """The follower touched the leader, a wall or an obstacle during the period."""
    energy_j: float
    """Electrical energy drawn by both motors during the period [J]."""
    leader_visible: bool
    """Some unshadowed part of the leader lay inside either sonar's beam when it fired
    (noise-free geometry, before the mirror test)."""
    echo_us: tuple[float, float]
    """The (left, right) echo pulse widths behind ``ticks`` [µs], inf for none: what a
    pin-level model of the modules (the firmware-in-the-loop harness) puts out."""
    leader_echo: tuple[bool, bool] = (False, False)
    """Per module: the reading the firmware gets this period (``ticks``, nonzero) is an echo
    whose first return came off the leader — after the mirror test, dropout, noise, range and
    crosstalk, i.e. the range it reports is the leader's."""


@dataclass(frozen=True)
class Randomized:
    """The physical parameters one episode actually uses (after domain randomisation)."""

    mass_scale: float = 1.0
    friction_scale: float = 1.0
    traction_scale: float = 1.0
    motor_constant_scale: tuple[float, float] = (1.0, 1.0)
    resistance_scale: tuple[float, float] = (1.0, 1.0)
    gearbox_scale: float = 1.0
    rotor_scale: float = 1.0
    battery_v: float = 12.0
    battery_r_ohm: float = 0.0
    deadband_duty: float = 0.0
    coast: bool = False
    beam_scale: float = 1.0
    max_incidence_deg: float = 20.0
    corner_echo_range_m: float = 1.0
    sonar_noise_std_m: float = 0.0
    nominal: bool = True
    """The configured world (randomisation off, or a nominal episode of the mix): no latency jitter."""
    mount_yaw_rad: tuple[float, float] = (0.0, 0.0)
    """Per module (left, right): yaw error of the mounting [rad]."""
    mount_offset_m: float = 0.0
    temperature_c: float = 20.0


def draw_randomization(cfg: EnvConfig, rng: np.random.Generator) -> Randomized:
    """The episode's parameters: the configured ones, or (randomisation on) drawn from
    ``randomization.ranges`` — always the same number of draws, in a fixed order."""
    mc = cfg.motor
    base = Randomized(
        motor_constant_scale=mc.side_constant_scale, resistance_scale=mc.side_resistance_scale,
        battery_v=mc.battery_v, battery_r_ohm=mc.battery_internal_resistance_ohm,
        deadband_duty=mc.deadband_duty, coast=mc.zero_duty == "coast",
        max_incidence_deg=cfg.sonar.max_incidence_deg, corner_echo_range_m=cfg.sonar.corner_echo_range_m,
        sonar_noise_std_m=cfg.sonar.noise_std_m, temperature_c=cfg.sonar.temperature_c)
    if not cfg.randomization.enabled:
        return base
    r = cfg.randomization.ranges
    u = rng.uniform(-1.0, 1.0, size=13).tolist()  # Python floats: numpy scalars are slow in the hot loop
    v = rng.uniform(0.0, 1.0, size=6).tolist()
    noise_std, temperature = float(rng.uniform(*r.sonar_noise_std_m)), float(rng.uniform(*r.temperature_c))
    if cfg.randomization.nominal_prob > 0.0 and rng.uniform() < cfg.randomization.nominal_prob:
        return base  # this episode in the nominal world (one draw more, only when the mix is on)

    def interval(iv, nominal, x):
        return nominal if iv is None else iv[0] + (iv[1] - iv[0]) * x

    k, rs = mc.side_constant_scale, mc.side_resistance_scale
    traction = 1.0 + r.traction_frac * u[2]
    return Randomized(
        nominal=False,
        mass_scale=1.0 + r.mass_frac * u[0],
        # the same rubber on the same floor: lateral and rolling friction follow the traction
        # draw, within friction_frac of it (a robot that grips less also skids more easily)
        friction_scale=traction * (1.0 + r.friction_frac * u[1]),
        traction_scale=traction,
        motor_constant_scale=(k[0] * (1.0 + r.motor_constant_frac * u[3]), k[1] * (1.0 + r.motor_constant_frac * u[4])),
        resistance_scale=(rs[0] * (1.0 + r.resistance_frac * u[5]), rs[1] * (1.0 + r.resistance_frac * u[6])),
        gearbox_scale=1.0 + r.gearbox_friction_frac * u[7],
        rotor_scale=1.0 + r.rotor_inertia_frac * u[8],
        battery_v=interval(r.battery_v, mc.battery_v, v[0]),
        battery_r_ohm=interval(r.battery_internal_resistance_ohm, mc.battery_internal_resistance_ohm, v[1]),
        deadband_duty=interval(r.deadband_duty, mc.deadband_duty, v[2]),
        coast=(not base.coast) if v[3] < r.coast_prob else base.coast,
        beam_scale=1.0 + r.beam_width_frac * u[12],
        max_incidence_deg=interval(r.max_incidence_deg, cfg.sonar.max_incidence_deg, v[4]),
        corner_echo_range_m=interval(r.corner_echo_range_m, cfg.sonar.corner_echo_range_m, v[5]),
        sonar_noise_std_m=noise_std,
        mount_yaw_rad=(math.radians(r.mount_yaw_deg * u[9]), math.radians(r.mount_yaw_deg * u[10])),
        mount_offset_m=r.mount_offset_m * u[11],
        temperature_c=temperature,
    )


@functools.lru_cache(maxsize=256)
def top_speed_m_s(params: Params, h: float) -> float:
    """A robot's straight-line top speed [m/s]: full duty on its weaker side, the stronger side
    trimmed until it drives straight (mismatched motors would otherwise circle at their mean
    speed), 3 s from rest on the Python reference core (the same figure whichever core steps the
    world). Whether it can keep a leader depends on it. Kept per robot: every episode of a
    nominal evaluation asks it of the same one."""
    core = PyCore(params)
    v, trim = (0.0, 0.0, 0.0), 0.0  # > 0: the right side trimmed, < 0: the left
    for _ in range(int(round(3.0 / h))):
        core.hold(1.0 - max(0.0, -trim), 1.0 - max(0.0, trim), h)
        v = core.step(*v)[:3]
        trim = min(0.5, max(-0.5, trim + 0.5 * v[2]))  # turning left (ω > 0): the right side is stronger
    return math.hypot(v[0], v[1])


class World:
    def __init__(self, cfg: EnvConfig, rng: np.random.Generator, scenario: str):
        self.cfg = cfg
        self.rng = rng
        self.params = draw_randomization(cfg, rng)
        p = self.params
        rc = cfg.robot
        self.drive = Drive.from_config(
            cfg.motor, battery_v=p.battery_v, battery_r_ohm=p.battery_r_ohm, constant_scale=p.motor_constant_scale,
            resistance_scale=p.resistance_scale, deadband_duty=p.deadband_duty, coast=p.coast,
            gearbox_scale=p.gearbox_scale, rotor_scale=p.rotor_scale)
        self.robot = SkidSteer(rc, self.drive, mass_scale=p.mass_scale, friction_scale=p.friction_scale,
                               traction_scale=p.traction_scale)
        self.sonar = SonarPair(cfg.sonar, yaw_offset_rad=p.mount_yaw_rad, mount_offset_m=p.mount_offset_m,
                               beam_scale=p.beam_scale, max_incidence_deg=p.max_incidence_deg,
                               corner_echo_range_m=p.corner_echo_range_m)
        self.h = cfg.timing.physics_dt_s
        self.substeps = cfg.timing.substeps
        self.delay_substeps = cfg.timing.delay_substeps
        rr = cfg.randomization
        self._delay_range = (rr.ranges.actuation_delay_s if rr.enabled and not p.nominal else None)
        self.duty = (0.0, 0.0)
        """The duties the motors have now (the last command, once its delay has passed)."""
        self.t = 0.0
        self.contacts = 0
        self._touched = False

        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        self.space = space
        body = pymunk.Body(self.robot.mass_kg, self.robot.inertia)
        shape = pymunk.Poly.create_box(body, (rc.length_m, rc.width_m))
        shape.filter = pymunk.ShapeFilter(categories=FOLLOWER_CATEGORY)
        shape.collision_type = FOLLOWER_TYPE
        shape.friction = 0.5
        space.add(body, shape)
        self.body, self.shape = body, shape
        self._step_body = _bind_body(self.robot.core, body)
        self.nose_m = rc.length_m / 2

        lc = cfg.leader
        self.scenario = make_scenario(scenario, rng, lc, self.nose_m)
        lead = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        x0, y0, th0 = self.scenario.start
        lead.position = (x0, y0)
        lead.angle = th0
        lshape = pymunk.Poly.create_box(lead, (lc.length_m, lc.width_m))
        lshape.collision_type = LEADER_TYPE
        space.add(lead, lshape)
        self.leader, self.leader_shape = lead, lshape
        self._leader_half = (lc.length_m / 2, lc.width_m / 2)
        self.leader_speed = 0.0
        self._leader_vel_angle: float | None = None  # heading of the last velocity written
        self._leader_w = 0.0  # angular velocity last written (a new kinematic body has 0)

        wc = cfg.world
        self.static_faces: list[tuple] = []
        """Faces of every wall and obstacle for the sonar (owner ids from 1)."""
        if wc.arena_half_size_m is not None:
            s = wc.arena_half_size_m
            self.add_room((-s, -s, s, s))
        for ob in wc.obstacles:
            self.add_box(ob.x_m, ob.y_m, ob.width_m, ob.height_m)
        for x0, y0, x1, y1 in self.scenario.room_walls:
            self.add_room((x0, y0, x1, y1))
        for x, y, wdt, hgt in self.scenario.furniture:
            self.add_box(x, y, wdt, hgt)
        space.on_collision(FOLLOWER_TYPE, None, begin=self._on_begin, separate=self._on_separate)
        self._bind_loop()

    _UNPICKLED = ("_step_body", "_loop", "_capsule")  # bound to this cpBody, cpSpace, bit generator: rebuilt

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLED}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._step_body = _bind_body(self.robot.core, self.body)
        self._bind_loop()

    def _bind_loop(self) -> None:
        """The compiled period bound to this world's cpSpace, leader and bit generator (made
        with the world and again on unpickling; None for the Python reference)."""
        self._loop = _compiled_leader(self.robot.core, self.space, self.leader, self.scenario, self.h)
        self._capsule = self.rng.bit_generator.capsule  # the compiled period draws from it
        self._set_loop_sonar()
        self.scenario._on_change = self._recompile_scenario

    def _recompile_scenario(self) -> None:
        """A parameter of the scenario changed: a new compiled loop with its parameters now (the
        state it runs on stays in the Python objects, so nothing else is lost)."""
        if getattr(self, "_loop", None) is not None:
            self._loop = _compiled_leader(self.robot.core, self.space, self.leader, self.scenario, self.h)
            self._set_loop_sonar()

    def _set_loop_sonar(self) -> None:
        """Give the compiled loop the sonar's part of the period (``Leader.set_sonar``): the
        compiled Sonar, the mounts, the leader's size, the static faces (again after each
        :meth:`add_room` / :meth:`add_box`), the shadow query and the signal model. Without a
        compiled sonar the loop is dropped: the period runs in the Python reference."""
        if getattr(self, "_loop", None) is None:
            return
        sonar = self.sonar
        if sonar._compiled is None:
            self._loop = None
            return
        from pymunk._chipmunk_cffi import ffi

        sc, p = self.cfg.sonar, self.params
        mounts = (*sonar.positions[0], sonar.yaws[0], *sonar.positions[1], sonar.yaws[1])
        f = RAY_FILTER
        self._loop.set_sonar(
            sonar._compiled, int(ffi.cast("uintptr_t", self.body._body)), mounts, self._leader_half,
            self.static_faces, _LOOP_FUNCTIONS[-1], (f.group, f.categories, f.mask),
            SonarSignal(dropout_prob=sc.dropout_prob, dropout_edge_gain=sc.dropout_edge_gain,
                        noise_edge_gain=sc.noise_edge_gain, min_range_m=sc.min_range_m, echo_tick_us=sc.echo_tick_us,
                        temperature_c=p.temperature_c, noise_std_m=p.sonar_noise_std_m),
            sonar.max_ticks, sc.fire_together, self.substeps)
        get_velocity, get_angle, get_angular_velocity = _ACCESSORS[:3]
        self._loop.set_truth(self.nose_m, get_velocity, get_angular_velocity)

    # -- static geometry -----------------------------------------------------------------------
    def add_room(self, bounds: tuple[float, float, float, float]) -> None:
        """Walls around the rectangle (x0, y0, x1, y1), seen from inside."""
        x0, y0, x1, y1 = bounds
        corners = [(x0, y0), (x0, y1), (x1, y1), (x1, y0)]  # clockwise: inward normals
        owner = len(self.static_faces) + 1
        for i in range(4):
            seg = pymunk.Segment(self.space.static_body, corners[i], corners[(i + 1) % 4], 0.01)
            seg.collision_type = OBSTACLE_TYPE
            self.space.add(seg)
        self.static_faces.extend(faces_of_polygon(corners, owner))
        self._set_loop_sonar()

    def add_box(self, x: float, y: float, width: float, height: float) -> None:
        """An axis-aligned obstacle box centred at (x, y)."""
        corners = [(x - width / 2, y - height / 2), (x + width / 2, y - height / 2),
                   (x + width / 2, y + height / 2), (x - width / 2, y + height / 2)]
        box = pymunk.Poly(self.space.static_body, corners)
        box.collision_type = OBSTACLE_TYPE
        self.space.add(box)
        self.static_faces.extend(faces_of_polygon(corners, len(self.static_faces) + 1))
        self._set_loop_sonar()

    def leader_faces(self) -> list[tuple]:
        x, y, th = self.leader_pose()
        return faces_of_box(x, y, th, self._leader_half[0], self._leader_half[1], LEADER)

    # -- contacts ------------------------------------------------------------------------------
    def _on_begin(self, arbiter, space, data) -> None:
        self.contacts += 1
        self._touched = True

    def _on_separate(self, arbiter, space, data) -> None:
        self.contacts = max(0, self.contacts - 1)

    # -- stepping ------------------------------------------------------------------------------
    def top_speed_m_s(self) -> float:
        """This robot's straight-line top speed [m/s] (:func:`top_speed_m_s`)."""
        return top_speed_m_s(self.robot.params, self.h)

    def body_velocity(self) -> tuple[float, float, float]:
        """Follower velocity in its own frame: (v_x, v_y, ω)."""
        b = self.body
        vx, vy = _GET_VELOCITY(b)
        ang = _GET_ANGLE(b)
        ca, sa = math.cos(ang), math.sin(ang)
        return ca * vx + sa * vy, -sa * vx + ca * vy, _GET_ANGULAR_VELOCITY(b)

    def step_physics(self, duty_l: float, duty_r: float) -> float:
        """Advance one physics step of ``physics_dt_s``; returns the battery energy [J].
        (:meth:`step_period` runs the same steps with the sonar between them; a test holds the
        two equal.)"""
        self.robot.hold(duty_l, duty_r, self.h)
        energy = self._step_body()
        self._drive_leader()
        self.space.step(self.h)
        self.t += self.h
        return energy

    def _drive_leader(self) -> None:
        lead, h = self.leader, self.h
        ang = _GET_ANGLE(lead)
        if self.scenario.uses_pose:
            x, y = _GET_POSITION(lead)
            v_cmd, w_cmd = self.scenario.command(self.t, (x, y, ang))
        else:
            v_cmd, w_cmd = self.scenario.command(self.t, None)
        dv, lim = v_cmd - self.leader_speed, LEADER_ACCEL_M_S2 * h
        dv = lim if dv > lim else (-lim if dv < -lim else dv)
        self.leader_speed += dv
        # pymunk's setters are costly from Python: write only what changed (the same values
        # as writing every step, so the motion is bit for bit the same)
        if dv != 0.0 or ang != self._leader_vel_angle:
            _SET_VELOCITY(lead, (self.leader_speed * math.cos(ang), self.leader_speed * math.sin(ang)))
            self._leader_vel_angle = ang
        if w_cmd != self._leader_w:
            _SET_ANGULAR_VELOCITY(lead, w_cmd)
            self._leader_w = w_cmd

    def step_period(self, duty_l: float, duty_r: float) -> PeriodResult:
        duty_l, duty_r = float(duty_l), float(duty_r)
        if self._loop is not None and not self._space_busy():  # the whole period in one compiled call
            self._touched = self.contacts > 0  # the callbacks (from cpSpaceStep) set it on a new contact
            va = self._leader_vel_angle
            lo, hi = self._delay_range or (0.0, 0.0)
            (t0, t1, w0, w1, e0, e1, visible, energy, dl, dr, self.t, self.leader_speed, va,
             self._leader_w) = self._loop.period(
                self.robot.core, self._capsule, lo, hi, self._delay_range is not None,
                self.delay_substeps, duty_l, duty_r, self.duty[0], self.duty[1], self.t, self.leader_speed,
                math.nan if va is None else va, self._leader_w)
            self._leader_vel_angle = None if math.isnan(va) else va
            self.duty = (dl, dr)
            self.robot.held_as(dl, dr, self.h)  # what hold_fresh records: the pair the core holds now
            return PeriodResult((t0, t1), self._touched or self.contacts > 0, energy, visible, (w0, w1), (e0, e1))
        sonar, space, body, lshape = self.sonar, self.space, self.body, self.leader_shape
        p = self.params
        noise = self.rng.standard_normal(2).tolist()
        drop = self.rng.random(2).tolist()
        half = self.substeps // 2
        delay = self.delay_substeps
        if self._delay_range is not None:  # latency jitter, drawn per period
            lo, hi = self._delay_range
            delay = int(round(self.rng.uniform(lo, hi) / self.h)) if hi > 0 else 0
        delay = min(delay, half)
        self._touched = self.contacts > 0
        together = self.cfg.sonar.fire_together
        widths = [math.inf, math.inf]
        leader = [False, False]
        visible = False
        # the sonar fires at substep 0 (and the right module at `half`), before that substep
        if together:
            lf = self.leader_faces()
            e = (sonar.cast(space, body, 0, lf, self.static_faces), sonar.cast(space, body, 1, lf, self.static_faces))
            for i in (0, 1):
                pos = sonar.sensor_pose(body, i)[:2]
                widths[i], leader[i] = sonar.echo_width_us(e[i], noise[i], drop[i], p.temperature_c,
                                                           p.sonar_noise_std_m, other=e[1 - i], own_pos=pos)
            visible = e[0].sees_leader or e[1].sees_leader
            energy = self._substeps(0, self.substeps, delay, duty_l, duty_r, 0.0)
        else:
            energy = 0.0
            for i, (k0, k1) in enumerate(((0, half), (half, self.substeps))):
                e = sonar.cast(space, body, i, self.leader_faces(), self.static_faces)
                widths[i], leader[i] = sonar.echo_width_us(e, noise[i], drop[i], p.temperature_c, p.sonar_noise_std_m)
                visible = visible or e.sees_leader
                energy = self._substeps(k0, k1, delay, duty_l, duty_r, energy)
        ticks = (sonar.width_to_ticks(widths[0]), sonar.width_to_ticks(widths[1]))
        echo = (leader[0] and ticks[0] != NO_ECHO, leader[1] and ticks[1] != NO_ECHO)
        return PeriodResult(ticks, self._touched or self.contacts > 0, energy, visible, (widths[0], widths[1]), echo)

    def _substeps(self, k0: int, k1: int, delay: int, duty_l: float, duty_r: float, energy: float) -> float:
        """Substeps k0..k1-1 of :meth:`step_period` (the duties become the motors' at substep
        ``delay``), adding each step's energy to ``energy`` in turn
        (the Python reference of ``_core.Leader.run`` and of the substeps in ``Leader.period``)."""
        h = self.h
        hold, step_body = self.robot.hold_fresh, self._step_body
        drive_leader, space_step = self._drive_leader, self.space.step
        for k in range(k0, k1):
            if k == delay or k == 0:  # k == 0: the period's first substep holds the current pair
                if k == delay:
                    self.duty = (duty_l, duty_r)
                hold(self.duty[0], self.duty[1], h)
            # the follower's physics step (step_physics's, with the sonar between: the env's hot path)
            energy += step_body()
            drive_leader()
            space_step(h)
            self.t += h
        return energy

    def _space_busy(self) -> bool:
        """pymunk has work queued that only its Python ``Space.step`` does (bodies to check,
        adds, removals or post-step callbacks): the compiled loop, which calls cpSpaceStep
        alone, steps this one through the Python reference."""
        sp = self.space
        return bool(sp._bodies_to_check or sp._add_later or sp._remove_later or sp._post_step_callbacks)

    def place_leader(self, x: float, y: float, theta: float = 0.0) -> None:
        """Move the leader (tests and tools); the spatial index follows at once."""
        self.leader.position = (x, y)
        self.leader.angle = theta
        self.space.reindex_shapes_for_body(self.leader)

    # -- ground truth (for rewards and evaluation, never for observations) ---------------------
    def bumper_point(self) -> tuple[float, float]:
        x, y, ang = self.follower_pose()
        return x + self.nose_m * math.cos(ang), y + self.nose_m * math.sin(ang)

    def gap_and_bearing(self, follower: tuple[float, float, float] | None = None,
                        leader: tuple[float, float, float] | None = None) -> tuple[float, float]:
        """Distance from the follower's bumper midpoint to the leader's hull [m] (negative when
        inside it), and the angle of the leader's centre seen from there relative to the
        heading [rad]. ``follower`` and ``leader`` are the poses if the caller has read them.

        The hull is the leader's box, so the distance is plain geometry in the leader's frame
        (the same as pymunk's ``point_query`` to rounding, without its call overhead).
        """
        fx, fy, fth = follower or self.follower_pose()
        lx, ly, lth = leader or self.leader_pose()
        bx, by = fx + self.nose_m * math.cos(fth), fy + self.nose_m * math.sin(fth)
        dx, dy = bx - lx, by - ly
        c, s = math.cos(lth), math.sin(lth)
        u = abs(c * dx + s * dy) - self._leader_half[0]
        v = abs(c * dy - s * dx) - self._leader_half[1]
        gap = math.hypot(max(u, 0.0), max(v, 0.0)) if u > 0.0 or v > 0.0 else max(u, v)
        return gap, math.remainder(math.atan2(-dy, -dx) - fth, 2 * math.pi)

    def truth(self) -> tuple[float, float, tuple, tuple, tuple, tuple]:
        """The ground truth the env reads each step, each body read once: gap, bearing, both
        poses, the follower's body-frame velocity and the leader's world-frame velocity. One
        compiled call (``Leader.truth``) or these methods (its Python reference)."""
        if self._loop is not None:
            return self._loop.truth()
        fpose, lpose = self.follower_pose(), self.leader_pose()
        return (*self.gap_and_bearing(fpose, lpose), fpose, lpose, self.body_velocity(), self.leader_velocity())

    def gap_m(self) -> float:
        return self.gap_and_bearing()[0]

    def follower_pose(self) -> tuple[float, float, float]:
        b = self.body
        x, y = _GET_POSITION(b)  # one read of each property (pymunk's accessors cost a frame each)
        return x, y, _GET_ANGLE(b)

    def leader_pose(self) -> tuple[float, float, float]:
        b = self.leader
        x, y = _GET_POSITION(b)
        return x, y, _GET_ANGLE(b)

    def leader_velocity(self) -> tuple[float, float, float]:
        """The leader's world-frame velocity and yaw rate (v_x, v_y, ω) — ground truth."""
        b = self.leader
        vx, vy = _GET_VELOCITY(b)
        return vx, vy, _GET_ANGULAR_VELOCITY(b)
