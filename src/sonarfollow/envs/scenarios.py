"""Scripted leader behaviours (SPEC §4), each a seeded generator of speed and yaw-rate commands.

A scenario draws its parameters from the ``rng`` it is built with, gives the leader's start
pose relative to the follower (which starts at the origin facing +x), and answers
``command(t, pose) -> (v [m/s], ω [rad/s])``, where ``pose`` is the leader's (x, y, θ) for a
scenario that declares ``uses_pose`` and None otherwise (reading it from pymunk every physics
step costs more than the rest of the leader). The leader's actual speed follows the command
with a bounded acceleration. Plain Python: no pymunk, no Gymnasium.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from sonarfollow.envs.config import SCENARIOS, LeaderConfig

LEADER_ACCEL_M_S2 = 1.0
"""Acceleration bound of the leader's speed [m/s²]."""


class Scenario:
    name = ""
    purpose = ""
    """Why the scenario is in the suite: what it tests."""
    trackable = True
    """Whether a follower can keep the leader at all (the oracle, which knows where it is, keeps
    its band more than half the time); False: it tests the search, not the tracking, and every
    table flags it (``evaluation/evaluate.py``)."""
    uses_pose = False
    room_walls: tuple[tuple[float, float, float, float], ...] = ()
    """Rooms (x0, y0, x1, y1) whose walls the world builds, seen from inside."""
    furniture: tuple[tuple[float, float, float, float], ...] = ()
    """Obstacle boxes (x, y, width, height) the world builds."""

    def __init__(self, rng: np.random.Generator, cfg: LeaderConfig, follower_nose_m: float):
        self.rng = rng
        self.cfg = cfg
        self.vmax = cfg.max_speed_m_s
        # start: the leader's rear at start_gap_m ahead of the follower's bumper
        x0 = follower_nose_m + cfg.start_gap_m + cfg.length_m / 2
        y0 = rng.uniform(-1, 1) * cfg.start_lateral_jitter_m
        th0 = math.radians(rng.uniform(-1, 1) * cfg.start_heading_jitter_deg)
        self.start = (x0, y0, th0)
        self.setup()

    def setup(self) -> None:
        pass

    STATE = ("turning", "done", "target")
    """What a script changes as it runs: the compiled command reads it before each run and
    writes it back (``envs/csrc/_period.c``); every other attribute is a parameter it was built with."""

    def __setattr__(self, name: str, value) -> None:
        object.__setattr__(self, name, value)
        # a parameter changed after the world compiled the script (tools and tests stop the
        # leader with scenario.v = 0.0): the world rebuilds its compiled copy
        hook = self.__dict__.get("_on_change")
        if hook is not None and name not in self.STATE and name != "_on_change":
            hook()

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_on_change"}  # the world sets it again

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def command(self, t: float, pose: tuple[float, float, float] | None) -> tuple[float, float]:
        raise NotImplementedError

    PEAK_SPEED_M_S: float | None = None
    """The most this scenario's leader is ever commanded [m/s] (None: ``leader.max_speed_m_s``;
    a number: a fixed speed of the script, whatever ``max_speed_m_s`` says)."""

    @classmethod
    def peak_speed_m_s(cls, max_speed_m_s: float) -> float:
        """The leader's stated peak speed: what the follower must be able to reach to keep it."""
        return max_speed_m_s if cls.PEAK_SPEED_M_S is None else cls.PEAK_SPEED_M_S

    def compiled(self) -> tuple[str, tuple[float, ...]] | None:
        """The kind and parameters of this command transcribed in C (``_core.Leader``,
        ``envs/csrc/_period.c``), or None: the compiled loop calls :meth:`command` back."""
        return None

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def sign(self) -> float:
        return 1.0 if self.rng.random() < 0.5 else -1.0


class Cruise(Scenario):
    name = "cruise"

    @classmethod
    def peak_speed_m_s(cls, max_speed_m_s: float) -> float:
        return 0.45 * max_speed_m_s / 0.7
    purpose = 'steady straight driving: the tracking error at speed'

    def setup(self):
        self.v = self.u(0.2, 0.45) * self.vmax / 0.7

    def compiled(self):
        return ("cruise", (self.v,))

    def command(self, t, pose):
        return self.v, 0.0


class SCurve(Scenario):
    name = "s_curve"
    PEAK_SPEED_M_S = 0.4
    purpose = 'continuous curves: lateral tracking of a leader that turns both ways'

    def setup(self):
        self.v = self.u(0.25, 0.4)
        self.amp = self.u(0.3, 0.6) * self.sign()
        self.period = self.u(6.0, 10.0)
        self.t0 = self.u(1.0, 3.0)

    def compiled(self):
        return ("s_curve", (self.v, self.amp, self.period, self.t0))

    def command(self, t, pose):
        if t < self.t0:
            return self.v, 0.0
        return self.v, self.amp * math.sin(2 * math.pi * (t - self.t0) / self.period)


class StopAndGo(Scenario):
    name = "stop_and_go"
    PEAK_SPEED_M_S = 0.45
    purpose = 'sudden stops and starts: holding the distance without hitting the leader'

    def setup(self):
        self.v = self.u(0.25, 0.45)
        self.switch = []
        t, going = 0.0, True
        while t < 600.0:
            t += self.u(2.0, 5.0) if going else self.u(1.0, 3.0)
            self.switch.append(t)
            going = not going

    def compiled(self):
        return ("stop_and_go", (self.v, *self.switch))

    def command(self, t, pose):
        k = bisect_right(self.switch, t)  # = np.searchsorted(side='right'), without the array
        return (self.v if k % 2 == 0 else 0.0), 0.0


class SharpTurn(Scenario):
    name = "sharp_turn"
    PEAK_SPEED_M_S = 0.35
    purpose = 'a sharp turn: keeping the leader in the narrow beams through it'

    def setup(self):
        self.v = self.u(0.2, 0.35)
        self.t_turn = self.u(3.0, 6.0)
        self.rate = self.u(1.0, 1.5) * self.sign()
        self.turn_s = (math.pi / 2) / abs(self.rate)
        self.t_turn2 = self.t_turn + self.turn_s + self.u(4.0, 8.0)
        self.rate2 = -self.rate if self.rng.random() < 0.5 else self.rate

    def compiled(self):
        return ("sharp_turn", (self.v, self.t_turn, self.turn_s, self.t_turn2, self.rate, self.rate2))

    def command(self, t, pose):
        if self.t_turn <= t < self.t_turn + self.turn_s:
            return self.v, self.rate
        if self.t_turn2 <= t < self.t_turn2 + self.turn_s:
            return self.v, self.rate2
        return self.v, 0.0


class SpeedRamp(Scenario):
    name = "speed_ramp"
    purpose = 'a leader speeding up to the top speed: falling behind, and catching up'

    def setup(self):
        self.lo = self.u(0.05, 0.15)
        self.hi = self.u(0.5, 1.0) * self.vmax
        self.ramp_s = self.u(10.0, 15.0)

    def compiled(self):
        return ("speed_ramp", (self.lo, self.hi, self.ramp_s))

    def command(self, t, pose):
        phase = (t % (2 * self.ramp_s)) / self.ramp_s
        frac = phase if phase <= 1 else 2 - phase
        return self.lo + (self.hi - self.lo) * frac, 0.0


class AbsentThenAppearing(Scenario):
    PEAK_SPEED_M_S = 0.35
    """The leader starts outside every cone, beside the follower's path, then drives across it
    and turns to lead."""

    name = "absent_then_appearing"
    purpose = 'the leader outside every cone at the start: acquiring it (its error is built in: it starts >= 2 m away)'
    uses_pose = True

    def setup(self):
        side = self.sign()
        self.side = side
        self.start = (self.u(2.2, 3.0), side * self.u(1.0, 1.5), -side * math.pi / 2)
        self.t_go = self.u(0.5, 3.0)
        self.v = self.u(0.2, 0.35)
        self.turning = False
        self.done = False

    def compiled(self):
        return ("absent_then_appearing", (self.t_go, self.v, self.side))  # state: turning, done (read, written)

    def command(self, t, pose):
        if t < self.t_go:
            return 0.0, 0.0
        x, y, th = pose
        if not self.done and not self.turning and self.side * y <= 0.15:
            self.turning = True
        if self.turning:
            if abs(math.remainder(th, 2 * math.pi)) < 0.05:
                self.turning, self.done = False, True
            else:
                return self.v, self.side * 1.5
        return self.v, 0.0


class LeavingCones(Scenario):
    name = "leaving_cones"
    purpose = "the leader turns out of the cones and drives off at about the follower's top speed: it tests the search and the reacquisition, not the tracking (no follower can keep it: the oracle's band time is under a quarter)"
    trackable = False

    def setup(self):
        self.v = self.u(0.2, 0.35)
        self.t_leave = self.u(3.0, 6.0)
        self.rate = 2.0 * self.sign()

    def compiled(self):
        return ("leaving_cones", (self.v, self.t_leave, self.rate, self.vmax))

    def command(self, t, pose):
        if t < self.t_leave:
            return self.v, 0.0
        if t < self.t_leave + (math.pi / 2) / abs(self.rate):
            return self.v, self.rate
        return self.vmax, 0.0


class RoomPatrol(Scenario):
    PEAK_SPEED_M_S = 0.4
    """In a room with furniture along the walls: the leader drives a loop, turning 90° toward
    the roomier side whenever a wall comes within ``turn_margin`` ahead. The room's size and
    offset and every piece of furniture are drawn from the seed, so the sonars see walls and
    clutter whenever they miss the leader (the source's own bench table holds such readings)."""

    name = "room_patrol"
    purpose = 'a room with furniture: echoes off walls and clutter whenever the sonars miss the leader'
    uses_pose = True
    size_m = ((6.0, 9.0), (4.0, 6.0))
    pieces = (3, 5)
    speed = (0.2, 0.4)
    stops = False

    def setup(self):
        length, width = self.u(*self.size_m[0]), self.u(*self.size_m[1])
        x0 = -self.u(1.0, 1.5)  # the back wall behind the follower
        y0 = -width / 2 + self.u(-0.4, 0.4)
        self.bounds = (x0, y0, x0 + length, y0 + width)
        self.room_walls = (self.bounds,)
        self.furniture = tuple(self._furniture(int(self.rng.integers(self.pieces[0], self.pieces[1] + 1))))
        self.v = self.u(*self.speed)
        self.turn_margin = 1.2 + self.cfg.length_m / 2
        self.rate = 1.0
        self.target: float | None = None
        self.switch = []
        if self.stops:
            t, going = 0.0, True
            while t < 600.0:
                t += self.u(3.0, 6.0) if going else self.u(1.0, 3.0)
                self.switch.append(t)
                going = not going

    def _furniture(self, n: int):
        """Boxes against the side and far walls, clear of the follower's start and the leader's
        lane (depth <= 0.45 m against a lane >= 0.9 m from every wall)."""
        x0, y0, x1, y1 = self.bounds
        out = []
        for _ in range(n):
            wall = int(self.rng.integers(3))  # 0 left (+y), 1 right (−y), 2 far (+x)
            size, depth = self.u(0.3, 1.0), self.u(0.2, 0.45)
            if wall == 2:
                y = self.u(y0 + size / 2, y1 - size / 2)
                out.append((x1 - depth / 2, y, depth, size))
            else:
                x = self.u(max(x0 + size / 2, 1.5), x1 - size / 2)
                y = (y1 - depth / 2) if wall == 0 else (y0 + depth / 2)
                out.append((x, y, size, depth))
        return out

    def compiled(self):
        # state: target (read before each compiled run, written when it changes)
        return ("room", (self.v, *self.bounds, self.turn_margin, self.rate, *self.switch))

    def command(self, t, pose):
        v = self.v
        if self.switch:
            v = self.v if bisect_right(self.switch, t) % 2 == 0 else 0.0
        x, y, th = pose
        if self.target is not None:
            err = math.remainder(self.target - th, 2 * math.pi)
            if abs(err) < 0.03:
                self.target = None
            else:
                return max(v, 0.1), math.copysign(self.rate, err)
        x0, y0, x1, y1 = self.bounds
        c, s = math.cos(th), math.sin(th)
        ahead = min((x1 - x) / c if c > 1e-6 else math.inf, (x0 - x) / c if c < -1e-6 else math.inf,
                    (y1 - y) / s if s > 1e-6 else math.inf, (y0 - y) / s if s < -1e-6 else math.inf)
        if ahead < self.turn_margin:
            # turn toward the side with more room: compare the distances to the walls left and right
            lx, ly = -s, c
            left = min((x1 - x) / lx if lx > 1e-6 else math.inf, (x0 - x) / lx if lx < -1e-6 else math.inf,
                       (y1 - y) / ly if ly > 1e-6 else math.inf, (y0 - y) / ly if ly < -1e-6 else math.inf)
            right = min((x1 - x) / -lx if lx < -1e-6 else math.inf, (x0 - x) / -lx if lx > 1e-6 else math.inf,
                        (y1 - y) / -ly if ly < -1e-6 else math.inf, (y0 - y) / -ly if ly > 1e-6 else math.inf)
            base = round(th / (math.pi / 2)) * (math.pi / 2)
            self.target = base + (math.pi / 2 if left >= right else -math.pi / 2)
            return max(v, 0.1), math.copysign(self.rate, math.remainder(self.target - th, 2 * math.pi))
        return v, 0.0


class RoomClutter(RoomPatrol):
    PEAK_SPEED_M_S = 0.3
    """A smaller, fuller room; the leader slower, with stops."""

    name = "room_clutter"
    purpose = 'a smaller, fuller room, the leader slower, with stops: clutter at short range'
    size_m = ((5.0, 6.5), (3.6, 4.5))
    pieces = (5, 8)
    speed = (0.15, 0.3)
    stops = True


REGISTRY: dict[str, type[Scenario]] = {
    cls.name: cls for cls in (Cruise, SCurve, StopAndGo, SharpTurn, SpeedRamp, AbsentThenAppearing, LeavingCones,
                              RoomPatrol, RoomClutter)
}
assert tuple(REGISTRY) == SCENARIOS  # noqa: S101 — a programming invariant, not input validation
TRACKABLE = frozenset(name for name, cls in REGISTRY.items() if cls.trackable)
"""The scenarios a follower can do (``Scenario.trackable``)."""


def make_scenario(name: str, rng: np.random.Generator, cfg: LeaderConfig, follower_nose_m: float) -> Scenario:
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(REGISTRY)}") from None
    return cls(rng, cfg, follower_nose_m)
