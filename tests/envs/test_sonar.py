"""The HC-SR04 model: geometry, timing code, quantisation and the error phenomena."""

import math

import numpy as np
import pytest

from sonarfollow.envs.config import load_env_config
from sonarfollow.envs.sonar import NO_ECHO, SonarPair, speed_of_sound_m_s
from sonarfollow.envs.world import World


BELIEF_PER_M = 2e4 / (58 * speed_of_sound_m_s(20.0))
"""Metres the firmware believes per true metre (58 µs/cm against the true speed of sound)."""


def _wall_world(dist_m, noise=0.0, drop=0.0, **sonar):
    cfg = load_env_config(overrides={
        "sonar": {"noise_std_m": noise, "dropout_prob": drop, **sonar},
        # a thick wall whose face is dist_m ahead of the bumper
        "world": {"obstacles": [{"x_m": 0.15 + dist_m + 0.5, "y_m": 0.0, "width_m": 1.0, "height_m": 4.0}]},
    })
    w = World(cfg, np.random.default_rng(0), "cruise")
    w.place_leader(-50.0, 50.0)
    w.scenario.v = 0.0
    return w


def test_wall_at_known_distance_reads_exact_without_noise():
    w = _wall_world(1.2)
    res = w.step_period(0.0, 0.0)
    s = w.sonar
    expected = s.path_to_ticks(2 * 1.2, 20.0)
    assert res.ticks == (expected, expected)
    # what the firmware believes: 58 µs/cm nominal against the true 343.4 m/s, within a tick
    assert s.ticks_to_range_m(expected) == pytest.approx(1.2 * BELIEF_PER_M, abs=4 / 5800)


def test_wall_reads_within_noise():
    w = _wall_world(1.0, noise=0.01)
    reads = [w.sonar.ticks_to_range_m(w.step_period(0.0, 0.0).ticks[0]) for _ in range(400)]
    scale = BELIEF_PER_M
    mean = np.mean(reads) / scale
    assert mean == pytest.approx(1.0, abs=0.003)
    assert np.std(reads) / scale == pytest.approx(0.01, rel=0.2)


def test_quantisation_and_no_echo_code_are_exact():
    cfg = load_env_config()
    s = SonarPair(cfg.sonar)
    c = speed_of_sound_m_s(20.0)
    # a path of exactly n ticks reads n; a hair shorter reads n-1 (the timer counts whole ticks)
    n = 1000
    path = n * 4e-6 * c
    assert s.path_to_ticks(path * (1 + 1e-9), 20.0) == n
    assert s.path_to_ticks(path * (1 - 1e-9), 20.0) == n - 1
    assert NO_ECHO == 0
    assert s.max_ticks == int(400 * 58 / 4)  # 4.0 m at the firmware's 58 µs/cm
    assert s.path_to_ticks(2 * 4.5, 20.0) == NO_ECHO
    assert s.ticks_to_range_m(NO_ECHO) == math.inf
    assert s.ticks_to_range_m(100) == pytest.approx(100 * 4 / 58 / 100)


def test_target_outside_the_cone_gives_no_echo():
    cfg = load_env_config(overrides={"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}})
    w = World(cfg, np.random.default_rng(0), "cruise")
    w.scenario.v = 0.0
    # 1.5 m ahead but 0.9 m to the side: 31° off axis, outside the beam and, for its corners,
    # outside the small-target beam (±20–25°)
    w.place_leader(1.5, 0.9)
    res = w.step_period(0.0, 0.0)
    assert res.ticks == (NO_ECHO, NO_ECHO)
    assert not res.leader_visible
    w.place_leader(1.5, 0.0)
    res = w.step_period(0.0, 0.0)
    assert res.ticks[0] != NO_ECHO and res.ticks[1] != NO_ECHO and res.leader_visible


def test_a_leader_beyond_the_range_is_neither_read_nor_visible():
    w = _quiet_world()
    w.place_leader(0.15 + 4.2 + 0.15, 0.0)  # its rear face 4.2 m ahead: beyond the 4 m range
    res = w.step_period(0.0, 0.0)
    assert res.ticks == (NO_ECHO, NO_ECHO) and not res.leader_visible
    w.place_leader(0.15 + 3.8 + 0.15, 0.0)
    res = w.step_period(0.0, 0.0)
    assert NO_ECHO not in res.ticks and res.leader_visible and res.leader_echo == (True, True)


def test_oblique_face_is_an_acoustic_mirror():
    """The leader's rear face 1.7 m ahead: it echoes square-on and at 15°, not at 30° (> the
    20° mirror limit; its corners are beyond the corner-echo range of 1.5 m)."""
    w = _quiet_world()
    reads = {}
    for deg in (0, 15, 30):
        w.place_leader(0.15 + 1.7 + 0.15, 0.0, math.radians(deg))
        reads[deg] = w.step_period(0.0, 0.0)
    assert reads[0].ticks[0] != NO_ECHO and reads[15].ticks[0] != NO_ECHO
    assert reads[30].ticks == (NO_ECHO, NO_ECHO) and reads[30].leader_visible


@pytest.mark.parametrize("rng_m, half_deg", [(0.3, 14.75), (1.0, 9.5), (2.0, 6.0)])
def test_beam_width_follows_the_measured_table(rng_m, half_deg):
    """A small post seen just inside the beam's half-width at its range, not just outside."""
    post = math.degrees(math.atan(0.012 / rng_m))  # the post's own half-width seen from the module
    for inside, delta in ((True, -1.0 - post), (False, 1.0 + post)):
        w = _quiet_world(corner_echo_range_m=0.0)
        w.place_leader(-50.0, 50.0)
        sx, sy, _ = w.sonar.sensor_pose(w.body, 0)
        b = math.radians(half_deg + delta)
        # a 2 cm post whose nearest face centre is at rng_m, bearing b from the left module
        cx, cy = sx + (rng_m + 0.01) * math.cos(b), sy + (rng_m + 0.01) * math.sin(b)
        w.add_box(cx, cy, 0.02, 0.02)
        echo = w.sonar.cast(w.space, w.body, 0, w.leader_faces(), w.static_faces)
        assert math.isfinite(echo.range_m) == inside, (rng_m, half_deg + delta)


def _brute_force_range(sonar, sx, sy, yaw, faces, n=4001):
    """Dense sampling of every face: the nearest point inside the beam and the mirror limit."""
    ux, uy = math.cos(yaw), math.sin(yaw)
    best = math.inf
    for x0, y0, ex, ey, length, nx, ny, _ in faces:
        dp = nx * (sx - x0) + ny * (sy - y0)
        if dp <= 0:
            continue
        for k in range(n):
            t = length * k / (n - 1)
            px, py = x0 + ex * t, y0 + ey * t
            dx, dy = px - sx, py - sy
            rho = math.hypot(dx, dy)
            off = abs(math.atan2(ux * dy - uy * dx, ux * dx + uy * dy))
            if off <= sonar.beam(rho) and dp / rho >= math.cos(math.atan(sonar.tan_mirror)):
                best = min(best, rho)
    return best


@pytest.mark.slow
def test_analytic_cone_matches_a_dense_reference_on_oblique_faces():
    """The exact cone test against 4001 samples per face, leader at random poses: the range
    differs by less than the sampling step (< 1 mm where the datasheet fan was off by 2.7 cm)."""
    w = _quiet_world(corner_echo_range_m=0.0)
    rng = np.random.default_rng(11)
    hits = 0
    for _ in range(60):
        w.place_leader(rng.uniform(0.4, 2.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi))
        faces = w.leader_faces()
        for i in (0, 1):
            sx, sy, yaw = w.sonar.sensor_pose(w.body, i)
            got = w.sonar.cast(w.space, w.body, i, faces).range_m
            ref = _brute_force_range(w.sonar, sx, sy, yaw, faces)
            if math.isinf(ref):
                assert math.isinf(got) or got - 0.001 <= _brute_force_range(w.sonar, sx, sy, yaw, faces, 40001)
            else:
                hits += 1
                assert got == pytest.approx(ref, abs=1e-3)
                assert got <= ref + 1e-9  # exact: never longer than any sampled point
    assert hits > 30


def test_a_nearer_box_shadows_the_wall_and_the_leader():
    w = _quiet_world([{"x_m": 2.5, "y_m": 0.0, "width_m": 0.2, "height_m": 3.0},
                      {"x_m": 1.0, "y_m": 0.0, "width_m": 0.1, "height_m": 0.6}])
    w.place_leader(1.8, 0.0)  # behind the small box, in front of the wall
    res = w.step_period(0.0, 0.0)
    near = w.sonar.path_to_ticks(2 * (0.95 - 0.15), 20.0)
    assert res.ticks[0] == pytest.approx(near, rel=0.01) and res.ticks[1] == pytest.approx(near, rel=0.01)
    assert not res.leader_visible and res.leader_echo == (False, False)


def test_weak_echoes_are_noisier_than_square_on_axis_ones():
    def spread(bearing_deg):
        w = _quiet_world(noise_std_m=0.005, corner_echo_range_m=0.0)
        w.place_leader(-50.0, 50.0)
        sx, sy, _ = w.sonar.sensor_pose(w.body, 0)
        b = math.radians(bearing_deg)
        w.add_box(sx + 1.01 * math.cos(b), sy + 1.01 * math.sin(b), 0.02, 0.02)
        reads = [w.step_period(0.0, 0.0).ticks[0] for _ in range(400)]
        return np.std([r for r in reads if r != NO_ECHO])

    edge_q = 9.0 / 9.5
    assert spread(9.0) / spread(0.0) == pytest.approx(1 + 2 * edge_q**2, rel=0.25)


def test_dropouts_at_the_configured_rate():
    w = _wall_world(1.0, drop=0.2)
    reads = [w.step_period(0.0, 0.0).ticks for _ in range(500)]
    rate = np.mean([t == NO_ECHO for pair in reads for t in pair])
    assert rate == pytest.approx(0.2, abs=0.04)


def test_crosstalk_when_fired_together_takes_the_shorter_path():
    # the left module faces a near wall, the right one a far wall: fired together,
    # the right one hears the left's echo first
    # (corners seen within the faces' beam, to 1 m: the geometry this case was laid out for)
    cfg = load_env_config(overrides={"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0, "fire_together": True,
                                               "corner_echo_range_m": 1.0,
                                               "small_target_half_width_deg": [[0.15, 20.0], [0.45, 9.5], [1.45, 9.5],
                                                                               [2.6, 2.6]]},
                                     "world": {"obstacles": [
                                         {"x_m": 0.75, "y_m": 0.4, "width_m": 0.2, "height_m": 0.5},
                                         {"x_m": 2.5, "y_m": -0.3, "width_m": 0.2, "height_m": 0.5}]}})
    w = World(cfg, np.random.default_rng(0), "cruise")
    w.place_leader(-50.0, 50.0)
    w.scenario.v = 0.0
    left, right = w.step_period(0.0, 0.0).ticks
    assert right < w.sonar.path_to_ticks(2 * 2.2, 20.0)  # not its own far wall
    assert abs(right - left) < 0.1 * left
    cfg2 = cfg.model_copy(update={"sonar": cfg.sonar.model_copy(update={"fire_together": False})})
    w2 = World(cfg2, np.random.default_rng(0), "cruise")
    w2.place_leader(-50.0, 50.0)
    _, right2 = w2.step_period(0.0, 0.0).ticks
    assert right2 > 1.5 * left


def test_speed_of_sound_from_temperature():
    assert speed_of_sound_m_s(20.0) == pytest.approx(343.42)
    cold = _wall_world(2.0, temperature_c=0.0).step_period(0, 0).ticks[0]
    hot = _wall_world(2.0, temperature_c=40.0).step_period(0, 0).ticks[0]
    assert cold > hot  # slower sound, longer echo


def _quiet_world(obstacles=(), **sonar):
    cfg = load_env_config(overrides={"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0, **sonar},
                                     "world": {"obstacles": list(obstacles)}})
    w = World(cfg, np.random.default_rng(0), "cruise")
    w.scenario.v = 0.0
    return w


def test_leader_echo_marks_readings_that_report_the_leader():
    w = _quiet_world()
    w.place_leader(1.5, 0.0)
    res = w.step_period(0.0, 0.0)
    assert res.leader_echo == (True, True) and res.leader_visible
    w.place_leader(1.5, 0.9)  # outside both beams (its corners: both small-target beams): nothing echoes
    res = w.step_period(0.0, 0.0)
    assert res.leader_echo == (False, False) and not res.leader_visible


def test_leader_echo_is_false_for_a_nearer_obstacle_in_the_same_cone():
    # a thin post off to the left, nearer than the leader: the left module hears its corner
    # (17° off its axis: a small target), the right one does not (24.5°, beyond ±23°); the
    # leader stays visible, but the left reading is the post's
    w = _quiet_world([{"x_m": 0.9, "y_m": 0.30, "width_m": 0.04, "height_m": 0.04}])
    w.place_leader(2.0, 0.0)
    res = w.step_period(0.0, 0.0)
    assert res.leader_visible
    assert res.leader_echo[0] is False
    corner = math.hypot(0.88 - 0.15, 0.28 - w.cfg.sonar.baseline_m / 2)
    assert res.ticks[0] == pytest.approx(w.sonar.path_to_ticks(2 * corner, 20.0), rel=0.01)
    assert res.leader_echo[1] is True


def test_leader_echo_is_false_after_a_dropout():
    w = _quiet_world(dropout_prob=1.0)
    w.place_leader(1.5, 0.0)
    res = w.step_period(0.0, 0.0)
    assert res.ticks == (NO_ECHO, NO_ECHO) and res.leader_echo == (False, False) and res.leader_visible


def test_leader_echo_follows_crosstalk():
    # fired together, the right module (facing a far wall) hears the left one's leader echo
    w = _quiet_world([{"x_m": 3.0, "y_m": -0.3, "width_m": 0.2, "height_m": 0.4}], fire_together=True,
                     corner_echo_range_m=0.0)
    w.place_leader(0.15 + 0.6 + 0.15, 0.26)  # in the left beam only
    res = w.step_period(0.0, 0.0)
    assert res.leader_echo == (True, True)
    assert res.ticks[1] < w.sonar.path_to_ticks(2 * 2.5, 20.0)
    w2 = _quiet_world([{"x_m": 3.0, "y_m": -0.3, "width_m": 0.2, "height_m": 0.4}], corner_echo_range_m=0.0)
    w2.place_leader(0.15 + 0.6 + 0.15, 0.26)
    res2 = w2.step_period(0.0, 0.0)
    assert res2.leader_echo == (True, False) and res2.ticks[1] > 2 * res2.ticks[0]


def test_beam_table_interpolates_and_holds_its_ends():
    from sonarfollow.envs.sonar import Beam

    b = Beam(((0.15, 20.0), (0.45, 9.5), (1.45, 9.5), (2.6, 2.6)))
    for rho, deg in ((0.0, 20.0), (0.15, 20.0), (0.3, 14.75), (0.45, 9.5), (1.0, 9.5), (2.025, 6.05), (2.6, 2.6),
                     (4.0, 2.6)):
        assert math.degrees(b(rho)) == pytest.approx(deg)
    assert math.degrees(Beam(((0.15, 20.0), (0.45, 9.5)), scale=1.2)(0.1)) == pytest.approx(24.0)


def _eager_first_return(sonar, space, body, i, leader_faces, static_faces):
    """Every face and corner examined, sorted, the first unshadowed one: the reference."""
    sx, sy, yaw = sonar.sensor_pose(body, i)
    ux, uy = math.cos(yaw), math.sin(yaw)
    cands = []
    for face in list(leader_faces) + list(static_faces):
        x0, y0, ex, ey, length, nx, ny, owner = face
        if nx * (sx - x0) + ny * (sy - y0) <= 0:
            continue
        e = sonar.face_return(sx, sy, ux, uy, face, True)
        if e is not None and e[0] <= sonar.cfg.max_range_m:
            cands.append((e[0], x0 + ex * e[1], y0 + ey * e[1]))
        for px, py in ((x0, y0), (x0 + ex * length, y0 + ey * length)):
            c = sonar.corner_return(sx, sy, ux, uy, px, py)
            if c is not None:
                cands.append((c[0], px, py))
    for rho, px, py in sorted(cands):
        if not sonar._shadowed(space, sx, sy, px, py, rho):
            return rho
    return math.inf


def test_lazy_static_search_finds_the_same_first_return_in_rooms():
    """The nearest-plane-first search over walls and furniture returns what examining every
    face and corner (then the first unshadowed one) returns, wherever the follower stands and
    looks in a cluttered room."""
    cfg = load_env_config(overrides={"sonar": {"noise_std_m": 0.0, "dropout_prob": 0.0}})
    rng = np.random.default_rng(9)
    finite = 0
    for seed in range(6):
        w = World(cfg, np.random.default_rng(seed), "room_clutter")
        x0, y0, x1, y1 = w.scenario.bounds
        for _ in range(15):
            w.body.position = (rng.uniform(x0 + 0.5, x1 - 0.5), rng.uniform(y0 + 0.5, y1 - 0.5))
            w.body.angle = rng.uniform(-math.pi, math.pi)
            w.space.reindex_shapes_for_body(w.body)
            lf = w.leader_faces()
            for i in (0, 1):
                got = w.sonar.cast(w.space, w.body, i, lf, w.static_faces).range_m
                ref = _eager_first_return(w.sonar, w.space, w.body, i, lf, w.static_faces)
                assert got == ref
                finite += math.isfinite(ref)
    assert finite > 80
