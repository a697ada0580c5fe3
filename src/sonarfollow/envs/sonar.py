"""Two HC-SR04 ultrasonic rangers on the follower's bumper (SPEC §2).

Produces exactly what the firmware reads: the echo pulse width in timer ticks
(``echo_tick_us`` µs each, an unsigned 16-bit count), with ``NO_ECHO`` (0) when the module
times out. The range the firmware believes is ``ticks · tick_us / us_per_cm`` centimetres —
the firmware uses the nominal 58 µs/cm, so the true speed of sound (from temperature) shows as
a scale error, as on the real robot.

**The beam** is the measured one, not the datasheet's 15°: a half-width θ(ρ) that depends on
the range ρ, piecewise linear through ``beam_half_width_deg`` (default: ±20° at 15 cm, ±9.5°
from 45 to 145 cm, narrowing by 0.06°/cm beyond — public bench tests against a flat panel held
square). **The geometry is exact**: no ray fan. Every surface is a set of flat faces (the
leader's box, obstacle boxes, walls); for a face in front of the module the returning points
are those

* inside the beam at their own range: |bearing off the axis| ≤ θ(ρ), and
* whose incidence (face normal against the line back to the module) is within the acoustic-
  mirror limit ``max_incidence_deg``: a smooth face echoes only while its normal points back
  within it (10–25° in the literature); beyond, the burst bounces away;

and the face's return is the nearest such point (distance grows monotonically away from the
foot of the perpendicular, so it is the feasible point closest to the foot: the beam edge is
found by a fixed-point iteration on θ(ρ) that converges to < 0.1 mm). The corners of boxes
echo as small targets (diffraction, the leader's wheels and edges) within the wider
small-target beam (``small_target_half_width_deg``: a 3.3 × 3.8 cm plate aimed back is seen at
±20–25° out to ~1.5 m) out to ``corner_echo_range_m``. The reading is the first echo over all faces and corners that is not
shadowed by a nearer surface (a pymunk segment query, only where more than one object is
around). Then: Gaussian range noise and random dropouts whose σ and odds grow with the echo's
weakness q ∈ [0, 1] (how far off the beam axis and off square it came back); with
``fire_together`` each module also hears the other's echo (crosstalk: the shorter path wins).
"""

from __future__ import annotations

import heapq
import math
from bisect import bisect_right
from typing import NamedTuple

import pymunk

from sonarfollow.contract import NO_ECHO, max_ticks_for  # the reading when no echo returns (the firmware's)
from sonarfollow.envs import core
from sonarfollow.envs.config import SonarConfig

FOLLOWER_CATEGORY = 0b10
RAY_FILTER = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ FOLLOWER_CATEGORY)

LEADER = 0
"""Owner id of the leader's faces; statics are numbered from 1."""

_BEAM_ITERATIONS = 8
_GET_ANGLE, _GET_POSITION = pymunk.Body.angle.fget, pymunk.Body.position.fget
_BEAM_TOL_M = 1e-5
"""The beam-edge iteration stops when the point moves less than this [m] (or the beam widens)."""


def speed_of_sound_m_s(temperature_c: float) -> float:
    return 331.3 + 0.606 * temperature_c


class Echo(NamedTuple):
    """The noise-free first return of one module."""

    range_m: float
    """Distance to the first surface that echoes, math.inf for none."""
    point: tuple[float, float] | None
    """World point of that return."""
    sees_leader: bool
    """Some unshadowed part of the leader lies inside the beam (geometry only, before the
    mirror test and noise)."""
    from_leader: bool = False
    """The first return (``range_m``, ``point``) came off the leader."""
    weakness: float = 0.0
    """q ∈ [0, 1]: 0 square on the beam axis, 1 at the beam edge or the mirror limit."""


def faces_of_box(cx: float, cy: float, angle: float, half_l: float, half_w: float, owner: int) -> list[tuple]:
    """The four outward faces of a box: (x0, y0, ex, ey, length, nx, ny, owner) each."""
    c, s = math.cos(angle), math.sin(angle)
    lx, ly, wx, wy = c * half_l, s * half_l, -s * half_w, c * half_w  # half-axes in the world
    L, W = 2.0 * half_l, 2.0 * half_w
    # counter-clockwise from the front-right corner; outward normal (e_y, −e_x)
    return [(cx + lx - wx, cy + ly - wy, -s, c, W, c, s, owner),      # front face, normal +x_body
            (cx + lx + wx, cy + ly + wy, -c, -s, L, -s, c, owner),    # left face, normal +y_body
            (cx - lx + wx, cy - ly + wy, s, -c, W, -c, -s, owner),    # rear face, normal −x_body
            (cx - lx - wx, cy - ly - wy, c, s, L, s, -c, owner)]      # right face, normal −y_body


def faces_of_polygon(corners, owner: int) -> list[tuple]:
    """Faces of a polygon given counter-clockwise (normals point out); clockwise gives inward
    normals (the walls of a room seen from inside)."""
    out = []
    for k in range(len(corners)):
        x0, y0 = corners[k]
        x1, y1 = corners[(k + 1) % len(corners)]
        length = math.hypot(x1 - x0, y1 - y0)
        ex, ey = (x1 - x0) / length, (y1 - y0) / length
        out.append((x0, y0, ex, ey, length, ey, -ex, owner))
    return out


class Beam:
    """The half-width θ(ρ) [rad] of the beam, piecewise linear in range, constant outside."""

    def __init__(self, table: tuple[tuple[float, float], ...], scale: float = 1.0):
        self.r = tuple(p[0] for p in table)
        self.th = tuple(math.radians(p[1]) * scale for p in table)
        self.max_rad = max(self.th)
        self.slope = tuple((self.th[k + 1] - self.th[k]) / (self.r[k + 1] - self.r[k]) for k in range(len(self.r) - 1))

    def __call__(self, rho: float) -> float:
        r = self.r
        if rho <= r[0]:
            return self.th[0]
        if rho >= r[-1]:
            return self.th[-1]
        k = bisect_right(r, rho) - 1  # r[k] < rho < r[k + 1]
        return self.th[k] + self.slope[k] * (rho - r[k])


class SonarSignal(NamedTuple):
    """The signal model of a reading (noise, dropouts, the speed of sound), as the compiled
    period reads it: by these names (``_period.c``: ``Leader.set_sonar``)."""

    dropout_prob: float
    dropout_edge_gain: float
    noise_edge_gain: float
    min_range_m: float
    echo_tick_us: float
    temperature_c: float
    noise_std_m: float


class SonarPair:
    """Geometry and signal model of the two modules. Index 0 is left (+y), 1 is right."""

    def __init__(self, cfg: SonarConfig, yaw_offset_rad: float | tuple[float, float] = 0.0,
                 mount_offset_m: float = 0.0, beam_scale: float = 1.0, max_incidence_deg: float | None = None,
                 corner_echo_range_m: float | None = None):
        """``yaw_offset_rad``: mounting error of both modules, or per module (left, right);
        ``beam_scale``, ``max_incidence_deg`` and ``corner_echo_range_m`` replace the configured
        beam (randomisation)."""
        self.cfg = cfg
        if isinstance(yaw_offset_rad, (int, float)):
            yaw_offset_rad = (yaw_offset_rad, yaw_offset_rad)
        half = cfg.baseline_m / 2
        toe = math.radians(cfg.mount_yaw_deg)
        self.positions = ((cfg.mount_x_m + mount_offset_m, half), (cfg.mount_x_m + mount_offset_m, -half))
        self.yaws = (toe + yaw_offset_rad[0], -toe + yaw_offset_rad[1])
        n = cfg.n_rays
        cone = math.radians(cfg.cone_deg)
        self.ray_angles = tuple(0.0 if n == 1 else -cone / 2 + cone * k / (n - 1) for k in range(n))
        """The datasheet cone as a ray fan: only the bench's pymunk floor uses it."""
        self.beam = Beam(cfg.beam_half_width_deg, beam_scale)
        self.small_beam = Beam(cfg.small_target_half_width_deg, beam_scale)
        """What a small target (a corner) is seen within: wider than a face's beam."""
        self.cull_rad = max(self.beam.max_rad, self.small_beam.max_rad)
        lim = cfg.max_incidence_deg if max_incidence_deg is None else max_incidence_deg
        self.tan_mirror = math.tan(math.radians(lim))
        self.corner_range_m = cfg.corner_echo_range_m if corner_echo_range_m is None else corner_echo_range_m
        self.max_ticks = self.range_to_ticks_nominal(cfg.max_range_m)
        self._compiled = self._compile()
        """The same geometry compiled (``_sonar.c``), or None: :meth:`cast_from` in Python."""

    def _compile(self):
        if core.choice() != "compiled":
            return None
        b, s = self.beam, self.small_beam
        return core.compiled.Sonar(self.cfg.max_range_m, self.corner_range_m, self.tan_mirror, b.r, b.th, b.slope,
                                   self.cull_rad, _BEAM_ITERATIONS, _BEAM_TOL_M, s.r, s.th, s.slope)

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_compiled": None}  # rebuilt from the same tables on unpickling

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._compiled = self._compile()

    # -- conversions the firmware shares ---------------------------------------------------
    def ticks_to_range_m(self, ticks: int) -> float:
        """What the firmware believes a reading means [m]; inf for NO_ECHO."""
        if ticks == NO_ECHO:
            return math.inf
        return ticks * self.cfg.echo_tick_us / self.cfg.us_per_cm / 100.0

    def range_to_ticks_nominal(self, range_m: float) -> int:
        return max_ticks_for(range_m, self.cfg.us_per_cm, self.cfg.echo_tick_us)

    def width_to_ticks(self, width_us: float) -> int:
        """What the firmware reads for an echo pulse of ``width_us``; NO_ECHO past the range."""
        if not math.isfinite(width_us):
            return NO_ECHO
        ticks = int(width_us / self.cfg.echo_tick_us)  # the timer counts whole ticks
        if ticks > self.max_ticks or ticks <= 0:
            return NO_ECHO
        return ticks

    def path_to_ticks(self, path_m: float, temperature_c: float) -> int:
        """Echo pulse width in ticks for a round-trip acoustic path; NO_ECHO past the range."""
        return self.width_to_ticks(path_m / speed_of_sound_m_s(temperature_c) * 1e6)

    # -- geometry ----------------------------------------------------------------------------
    def sensor_pose(self, body: pymunk.Body, index: int) -> tuple[float, float, float]:
        px, py = self.positions[index]
        ang = _GET_ANGLE(body)
        ca, sa = math.cos(ang), math.sin(ang)
        bx, by = _GET_POSITION(body)
        return bx + ca * px - sa * py, by + sa * px + ca * py, ang + self.yaws[index]

    def face_return(self, sx: float, sy: float, ux: float, uy: float, face: tuple, mirror: bool):
        """The nearest point of ``face`` inside the beam of a module at (sx, sy) facing (ux, uy),
        within the mirror limit if ``mirror``: (range, t along the face, weakness) or None."""
        x0, y0, ex, ey, length, nx, ny, _ = face
        qx, qy = x0 - sx, y0 - sy
        dp = -(nx * qx + ny * qy)  # distance of the module in front of the face's plane
        if dp <= 0.0:
            return None
        tf = -(ex * qx + ey * qy)  # foot of the perpendicular along the face
        lo, hi = 0.0, length
        if mirror:
            half = dp * self.tan_mirror
            lo = tf - half if tf - half > 0.0 else 0.0
            hi = tf + half if tf + half < length else length
            if lo > hi:
                return None
        beam = self.beam
        t = lo if tf < lo else (hi if tf > hi else tf)
        rho = math.hypot(dp, t - tf)
        th = beam(rho)
        cu_q = ux * qy - uy * qx  # cross(u, q0): bearing terms along the face are linear in t
        cu_e = ux * ey - uy * ex
        du_q = ux * qx + uy * qy
        du_e = ux * ex + uy * ey
        for _ in range(_BEAM_ITERATIONS):
            c, s = math.cos(th), math.sin(th)
            # inside the wedge: cross(b−, q) ≥ 0 and cross(b+, q) ≤ 0, b± = u rotated by ±θ;
            # cross(b±, q) = cos θ·cross(u, q) ∓ sin θ·dot(u, q), linear in t
            a0, a1 = c * cu_q + s * du_q, c * cu_e + s * du_e  # cross(b−, q(t)) = a0 + a1·t ≥ 0
            b0, b1 = c * cu_q - s * du_q, c * cu_e - s * du_e  # cross(b+, q(t)) = b0 + b1·t ≤ 0
            wlo, whi = lo, hi
            if a1 > 0.0:
                x = -a0 / a1
                if x > wlo:
                    wlo = x
            elif a1 < 0.0:
                x = -a0 / a1
                if x < whi:
                    whi = x
            elif a0 < 0.0:
                return None
            if b1 < 0.0:
                x = -b0 / b1
                if x > wlo:
                    wlo = x
            elif b1 > 0.0:
                x = -b0 / b1
                if x < whi:
                    whi = x
            elif b0 > 0.0:
                return None
            if wlo > whi:
                return None
            t_new = wlo if tf < wlo else (whi if tf > whi else tf)
            rho = math.hypot(dp, t_new - tf)
            th_new = beam(rho)
            converged = abs(t_new - t) < _BEAM_TOL_M or th_new >= th
            t, th = t_new, th_new
            if converged:
                break
        qtx, qty = qx + ex * t, qy + ey * t
        off = abs(math.atan2(ux * qty - uy * qtx, ux * qtx + uy * qty))
        weak = min(1.0, off / th) if th > 0 else 1.0
        if mirror and self.tan_mirror > 0:
            weak = max(weak, min(1.0, abs(t - tf) / (dp * self.tan_mirror)))
        return rho, t, weak

    def corner_return(self, sx, sy, ux, uy, px, py):
        """A corner as a small target: (range, weakness) if inside the small-target beam and in range."""
        dx, dy = px - sx, py - sy
        rho = math.hypot(dx, dy)
        if rho > self.corner_range_m or rho <= 0.0:
            return None
        off = abs(math.atan2(ux * dy - uy * dx, ux * dx + uy * dy))
        th = self.small_beam(rho)
        if off > th:
            return None
        return rho, off / th if th > 0 else 1.0

    def cast(self, space: pymunk.Space, body: pymunk.Body, index: int, leader_faces: list,
             static_faces: list = ()) -> Echo:
        """The noise-free first return of module ``index``. With statics present, every
        return (and the leader's visibility) is checked for shadowing by a nearer surface."""
        sx, sy, yaw = self.sensor_pose(body, index)
        ux, uy = math.cos(yaw), math.sin(yaw)
        if self._compiled is not None:
            return Echo(*self._compiled.cast(sx, sy, ux, uy, leader_faces, static_faces, self._shadowed, space))
        return self.cast_from(space, sx, sy, ux, uy, leader_faces, static_faces)

    def cast_from(self, space: pymunk.Space, sx: float, sy: float, ux: float, uy: float, leader_faces: list,
                  static_faces: list = ()) -> Echo:
        """:meth:`cast` from a module at (sx, sy) facing (ux, uy): the Python reference of the
        compiled ``Sonar.cast`` (``_sonar.c``)."""
        max_r, corner_r = self.cfg.max_range_m, self.corner_range_m
        tan_m = self.tan_mirror
        cands = []
        seen = []  # a point of the leader inside the beam per front face
        pending = []  # static faces in front: (distance of their plane, order, face)
        # the widest either beam gets (faces', small targets'): a face with both ends beyond one
        # edge of it is culled
        tmax = self.cull_rad
        cm, sm = math.cos(tmax), math.sin(tmax)
        bmx, bmy = ux * cm + uy * sm, uy * cm - ux * sm  # right edge direction (u rotated by −θ)
        bpx, bpy = ux * cm - uy * sm, uy * cm + ux * sm  # left edge
        wide = tmax < math.pi / 2
        for group, faces in ((True, leader_faces), (False, static_faces)):
            for face in faces:
                x0, y0, ex, ey, length, nx, ny, owner = face
                dp = nx * (sx - x0) + ny * (sy - y0)
                if dp <= 0.0:
                    continue  # the module is behind this face
                if dp > max_r:
                    continue
                if wide:
                    qx, qy = x0 - sx, y0 - sy
                    rx, ry = qx + ex * length, qy + ey * length
                    if (bmx * qy - bmy * qx < 0.0 and bmx * ry - bmy * rx < 0.0) or (
                            bpx * qy - bpy * qx > 0.0 and bpx * ry - bpy * rx > 0.0):
                        continue  # wholly right of the right edge, or left of the left one
                if not group:
                    pending.append((dp, len(pending), face))  # examined lazily, nearest plane first
                    continue
                if group:
                    vis = self.face_return(sx, sy, ux, uy, face, False)
                    if vis is None or vis[0] > max_r:
                        echo = None
                    else:
                        seen.append((vis[0], x0 + ex * vis[1], y0 + ey * vis[1]))
                        tf = ex * (sx - x0) + ey * (sy - y0)
                        # the nearest beam point of the whole face is the echo if it passes the mirror test
                        echo = vis if abs(vis[1] - tf) <= dp * tan_m else self.face_return(sx, sy, ux, uy, face, True)
                if echo is not None and echo[0] <= max_r:
                    cands.append((echo[0], x0 + ex * echo[1], y0 + ey * echo[1], owner, echo[2]))
                if dp <= corner_r:  # the ends of a front face are visible corners
                    for px, py in ((x0, y0), (x0 + ex * length, y0 + ey * length)):
                        c = self.corner_return(sx, sy, ux, uy, px, py)
                        if c is not None:
                            cands.append((c[0], px, py, owner, c[1]))
        shadowing = bool(static_faces)
        if shadowing:
            sees = any(not self._shadowed(space, sx, sy, px, py, rho) for rho, px, py in seen)
        else:
            sees = bool(seen)
        # the first unshadowed return: a static face is examined only while its plane is nearer
        # than the best return so far (none of its points, corners included, can be nearer)
        pending.sort()
        heapq.heapify(cands)
        i = 0
        while True:
            bound = cands[0][0] if cands else math.inf
            while i < len(pending) and pending[i][0] < bound:
                dp, _, face = pending[i]
                i += 1
                x0, y0, ex, ey, length, _, _, owner = face
                echo = self.face_return(sx, sy, ux, uy, face, True)
                if echo is not None and echo[0] <= max_r:
                    heapq.heappush(cands, (echo[0], x0 + ex * echo[1], y0 + ey * echo[1], owner, echo[2]))
                if dp <= corner_r:
                    for px, py in ((x0, y0), (x0 + ex * length, y0 + ey * length)):
                        c = self.corner_return(sx, sy, ux, uy, px, py)
                        if c is not None:
                            heapq.heappush(cands, (c[0], px, py, owner, c[1]))
                bound = cands[0][0] if cands else math.inf
            if not cands:
                return Echo(math.inf, None, sees)
            rho, px, py, owner, weak = heapq.heappop(cands)
            if shadowing and self._shadowed(space, sx, sy, px, py, rho):
                continue
            return Echo(rho, (px, py), sees or owner == LEADER, owner == LEADER, weak)

    def _shadowed(self, space, sx, sy, px, py, rho) -> bool:
        """Something lies between the module and the point (2 cm short of it: walls have a
        1 cm radius)."""
        if rho <= 0.03:
            return False
        f = (rho - 0.02) / rho
        return space.segment_query_first((sx, sy), (sx + (px - sx) * f, sy + (py - sy) * f), 0.0, RAY_FILTER) is not None

    def echo_width_us(self, echo: Echo, noise: float, dropout_u: float, temperature_c: float,
                      noise_std_m: float, other: Echo | None = None, own_pos=None) -> tuple[float, bool]:
        """The echo pulse the module puts out for a noise-free echo [µs] (inf for none), and
        whether that pulse is the leader's echo.

        ``noise`` is a standard normal draw, ``dropout_u`` a uniform draw; ``other`` is the
        other module's echo when both fire together (crosstalk: the shorter acoustic path wins,
        and it is the leader's when the surface it came off is). σ and the dropout odds grow
        with the echo's weakness q: σ·(1 + noise_edge_gain·q²), p·(1 + dropout_edge_gain·q²).
        The firmware's reading is :meth:`width_to_ticks` of the width.
        """
        cfg = self.cfg
        path, leader, weak = 2.0 * echo.range_m, echo.from_leader, echo.weakness
        if other is not None and other.point is not None and own_pos is not None:
            cross = other.range_m + math.hypot(other.point[0] - own_pos[0], other.point[1] - own_pos[1])
            if cross < path:
                path, leader, weak = cross, other.from_leader, other.weakness
        q2 = weak * weak
        if dropout_u < cfg.dropout_prob * (1.0 + cfg.dropout_edge_gain * q2):
            return math.inf, False
        if math.isinf(path):
            return math.inf, False
        path = max(path + 2.0 * noise * noise_std_m * (1.0 + cfg.noise_edge_gain * q2), 2.0 * cfg.min_range_m)
        width = path / speed_of_sound_m_s(temperature_c) * 1e6
        if width <= (self.max_ticks + 1) * cfg.echo_tick_us:
            return width, leader
        return math.inf, False
