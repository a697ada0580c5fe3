"""The beam against the published HC-SR04 bench measurements it is built from (SPEC §2), one
test per published figure, each within 2°: a flat panel held square (±20° at 15 cm, ±9–10°
from 45 to 145 cm, narrowing by 0.06°/cm beyond), a small plate aimed back (3.3 × 3.8 cm: seen
at ±20–25° out to ~1.5 m), and a smooth face's mirror limit (it echoes only while its normal
points back within roughly 10–25°). A module at the origin facing +x, no noise."""

import math

import numpy as np
import pytest

from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar import SonarPair, faces_of_box

TOL_DEG = 2.0


@pytest.fixture(scope="module")
def sonar():
    return SonarPair(load_env_config().sonar)


def _edge_deg(visible, lo=0.0, hi=45.0) -> float:
    """The largest bearing [°] at which ``visible(bearing_rad)`` holds (bisection)."""
    assert visible(math.radians(lo)) and not visible(math.radians(hi))
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if visible(math.radians(mid)) else (lo, mid)
    return lo


def _panel_held_square(sonar, rho, bearing, half_w=0.0025):
    """A tiny flat panel (the beam itself, not the panel's size) facing the module square-on,
    its nearest point at ``bearing`` and range ``rho``: its face's return, corners left out."""
    x, y = rho * math.cos(bearing), rho * math.sin(bearing)
    front = [f for f in faces_of_box(x + 0.005, y + half_w, 0.0, 0.005, half_w, 0) if f[5] < 0][0]  # normal −x
    return sonar.face_return(0.0, 0.0, 1.0, 0.0, front, True) is not None


@pytest.mark.parametrize("rho, published_deg", [(0.15, 20.0), (0.45, 9.5), (0.95, 9.5), (1.45, 9.5),
                                                (2.0, 9.5 - 0.06 * 55), (2.6, 9.5 - 0.06 * 115)])
def test_a_flat_panel_held_square(sonar, rho, published_deg):
    edge = _edge_deg(lambda b: _panel_held_square(sonar, rho, b))
    assert edge == pytest.approx(published_deg, abs=TOL_DEG)


def _plate_aimed_back(sonar, rho, bearing):
    """A 3.3 × 3.8 cm plate at ``bearing`` and ``rho``, turned to face the module: seen at all
    (its face within the mirror limit, or an edge or corner as a small target)?"""
    x, y = rho * math.cos(bearing), rho * math.sin(bearing)
    faces = faces_of_box(x + 0.002 * math.cos(bearing), y + 0.002 * math.sin(bearing), bearing, 0.002, 0.019, 0)
    return math.isfinite(sonar.cast_from(None, 0.0, 0.0, 1.0, 0.0, faces, []).range_m)


@pytest.mark.parametrize("rho", [0.3, 0.5, 1.0, 1.4])
def test_a_small_plate_aimed_back_is_seen_at_20_to_25_degrees(sonar, rho):
    edge = _edge_deg(lambda b: _plate_aimed_back(sonar, rho, b))
    assert 20.0 - TOL_DEG <= edge <= 25.0 + TOL_DEG, edge


def test_a_small_plate_is_not_seen_far_beyond_1_5_m(sonar):
    assert _plate_aimed_back(sonar, 1.4, 0.0)
    assert not _plate_aimed_back(sonar, 1.5 + 0.3, math.radians(12.0))  # off the faces' beam, past the small-target range


@pytest.mark.parametrize("rho", [0.5, 1.0, 2.0])
def test_a_smooth_face_echoes_only_while_its_normal_points_back_within_10_to_25_degrees(sonar, rho):
    """A wide wall ahead, turned by α about the point on the axis: every echo it gives comes off a
    point whose normal points back within the mirror limit, and that limit is in [10°, 25°]."""
    lim = math.degrees(math.atan(sonar.tan_mirror))
    assert 10.0 <= lim <= 25.0
    for alpha in np.radians(np.arange(0.0, 60.0, 2.5)):
        n = (-math.cos(alpha), -math.sin(alpha))  # the wall's normal, towards the module
        e = (-n[1], n[0])
        x0, y0 = rho - 3.0 * e[0], -3.0 * e[1]  # a 6 m wall: its ends far outside the beam
        face = (x0, y0, e[0], e[1], 6.0, n[0], n[1], 0)
        hit = sonar.face_return(0.0, 0.0, 1.0, 0.0, face, True)
        if hit is None:
            continue
        px, py = x0 + e[0] * hit[1], y0 + e[1] * hit[1]
        back = (-px / math.hypot(px, py), -py / math.hypot(px, py))
        incidence = math.degrees(math.acos(max(-1.0, min(1.0, n[0] * back[0] + n[1] * back[1]))))
        assert incidence <= lim + 1e-6, (rho, math.degrees(alpha), incidence)
    # square on it always echoes; turned past the mirror limit plus the beam, never
    beam_deg = math.degrees(sonar.beam(rho))
    for alpha_deg, seen in ((0.0, True), (lim + beam_deg + 3.0, False)):
        a = math.radians(alpha_deg)
        n, e = (-math.cos(a), -math.sin(a)), (math.sin(a), -math.cos(a))
        face = (rho - 3.0 * e[0], -3.0 * e[1], e[0], e[1], 6.0, n[0], n[1], 0)
        assert (sonar.face_return(0.0, 0.0, 1.0, 0.0, face, True) is not None) == seen, alpha_deg
