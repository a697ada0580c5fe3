/* sonarfollow.envs._core.Leader — the scripted leader's drive and the world's substep loop
 * compiled: World._drive_leader and the substeps of World.step_period (envs/world.py), with the
 * commands of the scenarios that need no pose (envs/scenarios.py: Cruise, SCurve, StopAndGo,
 * SharpTurn, SpeedRamp, LeavingCones) transcribed operation for operation, and cpSpaceStep
 * called through its address (what pymunk's Space.step calls through cffi).
 *
 * Bit-exact with the Python reference by the same rules as _core.c: the same IEEE operations in
 * the same order, -ffp-contract=off, libm's own sin and cos, Python's float % (float_rem) and
 * bisect_right spelt out. A scenario that steers by the leader's pose (absent_then_appearing,
 * room_patrol, room_clutter: they keep state between calls) is called back: its Python
 * command(t, (x, y, θ)) runs from here, the state stays in the Python object.
 *
 * pymunk's collision callbacks (World._on_begin/_on_separate) still fire from inside
 * cpSpaceStep through cffi. What Space.step does besides cpSpaceStep (the add/remove queued
 * during a step, post-step callbacks) is not done here: World refuses this path when any is
 * pending (world.py: _compiled_leader).
 */
#include "_core.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "numpy/random/distributions.h"

typedef struct { double x, y; } LVect; /* cpVect */
typedef LVect (*lget_vect_fn)(void *);
typedef double (*lget_double_fn)(void *);
typedef void (*lset_vect_fn)(void *, LVect);
typedef void (*lset_double_fn)(void *, double);
typedef void (*space_step_fn)(void *, double);

enum { K_CALLBACK, K_CRUISE, K_SCURVE, K_STOPGO, K_SHARP, K_RAMP, K_LEAVING, K_ABSENT, K_ROOM, K_COUNT };
static const char *const KIND_NAMES[K_COUNT] = {"callback", "cruise", "s_curve", "stop_and_go", "sharp_turn",
                                                "speed_ramp", "leaving_cones", "absent_then_appearing", "room"};
/* the number of parameters each kind takes (stop_and_go: v, then its switch times; room: v,
 * x0, y0, x1, y1, turn_margin, rate, then its switch times) */
static const int KIND_PARAMS[K_COUNT] = {0, 1, 4, -1, 6, 3, 4, 3, -7};

typedef struct {
    PyObject_HEAD
    PyObject *body, *space, *command; /* kept alive: the leader Body, the Space, the callback */
    PyObject *scenario; /* absent_then_appearing, room: the Scenario whose state (turning, done;
                         * target) the commands keep: read before each run, written when changed */
    int turning, done, has_target;
    double target;
    int uses_pose;
    void *cp_body, *cp_space;
    space_step_fn space_step;
    lget_double_fn get_angle;
    lget_vect_fn get_position;
    lset_vect_fn set_velocity;
    lset_double_fn set_angular_velocity;
    double h, accel;
    int kind;
    double p[7];
    double *sw; /* stop_and_go's and room's switch times */
    Py_ssize_t n_sw;
    /* the sonar's part of the period (set_sonar): the compiled Sonar, the follower's cpBody, the
     * modules' mounts, the leader's half-sizes, the static faces, the shadow query, the signal */
    PyObject *sonar;
    void *f_body;
    double mount[2][3]; /* per module: x, y in the body frame, yaw */
    double half_l, half_w;
    SfFace *stat;
    Py_ssize_t n_stat;
    SfShadow shadow;
    /* sonar.SonarSignal, by its field names */
    double dropout_prob, dropout_edge_gain, noise_edge_gain, min_range_m, echo_tick_us, temperature_c, noise_std_m;
    double max_width;
    long max_ticks;
    int together, substeps;
    /* the ground truth (set_truth): the bumper's offset and the velocity accessors */
    double nose;
    lget_vect_fn get_velocity;
    lget_double_fn get_angular_velocity;
} Leader;

/* sonar.SonarSignal, read by its field names into the Leader fields of the same names */
static const SfField SIGNAL_FIELDS[] = {
    SF_FIELD(Leader, 'd', dropout_prob), SF_FIELD(Leader, 'd', dropout_edge_gain),
    SF_FIELD(Leader, 'd', noise_edge_gain), SF_FIELD(Leader, 'd', min_range_m), SF_FIELD(Leader, 'd', echo_tick_us),
    SF_FIELD(Leader, 'd', temperature_c), SF_FIELD(Leader, 'd', noise_std_m)};

static PyTypeObject LeaderType;

/* CPython's float_rem (x % y) */
static double py_fmod(double vx, double wx) {
    double mod = fmod(vx, wx);
    if (mod) {
        if ((wx < 0) != (mod < 0)) mod += wx;
    } else {
        mod = copysign(0.0, wx);
    }
    return mod;
}

/* bisect.bisect_right(a, x) */
static Py_ssize_t bisect_right(const double *a, Py_ssize_t n, double x) {
    Py_ssize_t lo = 0, hi = n;
    while (lo < hi) {
        Py_ssize_t mid = (lo + hi) / 2;
        if (x < a[mid]) hi = mid;
        else lo = mid + 1;
    }
    return lo;
}

/* CPython's round(x) of a double (half to even), as a double: x finite */
static double py_round(double x) {
    double r = round(x);
    if (fabs(x - trunc(x)) == 0.5) r = 2.0 * round(x / 2.0);
    return r;
}

static double py_remainder(double x, double y);

static inline double min4(double a, double b, double c, double d) { /* min(a, b, c, d) */
    double m = a;
    if (b < m) m = b;
    if (c < m) m = c;
    if (d < m) m = d;
    return m;
}

/* the distance ahead to the room's walls along (c, s) from (x, y) (RoomPatrol.command's min) */
static double to_walls(const double *p, double x, double y, double c, double s) {
    double x0 = p[1], y0 = p[2], x1 = p[3], y1 = p[4];
    return min4(c > 1e-6 ? (x1 - x) / c : Py_HUGE_VAL, c < -1e-6 ? (x0 - x) / c : Py_HUGE_VAL,
                s > 1e-6 ? (y1 - y) / s : Py_HUGE_VAL, s < -1e-6 ? (y0 - y) / s : Py_HUGE_VAL);
}

/* the scenario's state into the Python object (only what changed) */
static int write_state(Leader *L, int turning, int done, int has_target, double target) {
    if (L->kind == K_ABSENT) {
        if (turning != L->turning && PyObject_SetAttrString(L->scenario, "turning", turning ? Py_True : Py_False))
            return -1;
        if (done != L->done && PyObject_SetAttrString(L->scenario, "done", done ? Py_True : Py_False)) return -1;
    } else if (has_target != L->has_target || (has_target && target != L->target)) {
        PyObject *v = has_target ? PyFloat_FromDouble(target) : Py_NewRef(Py_None);
        if (v == NULL) return -1;
        int r = PyObject_SetAttrString(L->scenario, "target", v);
        Py_DECREF(v);
        if (r) return -1;
    }
    L->turning = turning; L->done = done; L->has_target = has_target; L->target = target;
    return 0;
}

/* the scenario's state from the Python object (before a run: the reference may have stepped it) */
static int read_state(Leader *L) {
    if (L->kind == K_ABSENT) {
        PyObject *a = PyObject_GetAttrString(L->scenario, "turning");
        if (a == NULL) return -1;
        int turning = PyObject_IsTrue(a);
        Py_DECREF(a);
        PyObject *b = PyObject_GetAttrString(L->scenario, "done");
        if (b == NULL) return -1;
        int done = PyObject_IsTrue(b);
        Py_DECREF(b);
        if (turning < 0 || done < 0) return -1;
        L->turning = turning; L->done = done;
    } else if (L->kind == K_ROOM) {
        PyObject *a = PyObject_GetAttrString(L->scenario, "target");
        if (a == NULL) return -1;
        L->has_target = a != Py_None;
        L->target = L->has_target ? PyFloat_AsDouble(a) : 0.0;
        Py_DECREF(a);
        if (PyErr_Occurred()) return -1;
    }
    return 0;
}

/* AbsentThenAppearing.command: p = (t_go, v, side) */
static int cmd_absent(Leader *L, double t, double y, double th, double *v, double *w) {
    const double *p = L->p;
    if (t < p[0]) { *v = 0.0; *w = 0.0; return 0; }
    int turning = L->turning, done = L->done;
    if (!done && !turning && p[2] * y <= 0.15) turning = 1;
    *v = p[1]; *w = 0.0;
    if (turning) {
        if (fabs(py_remainder(th, 2 * M_PI)) < 0.05) { turning = 0; done = 1; }
        else *w = p[2] * 1.5;
    }
    return write_state(L, turning, done, 0, 0.0);
}

/* RoomPatrol.command: p = (v, x0, y0, x1, y1, turn_margin, rate), the switch times */
static int cmd_room(Leader *L, double t, double x, double y, double th, double *v_out, double *w_out) {
    const double *p = L->p;
    double v = p[0], rate = p[6];
    if (L->n_sw) v = bisect_right(L->sw, L->n_sw, t) % 2 == 0 ? p[0] : 0.0;
    double vmin = 0.1 > v ? 0.1 : v; /* max(v, 0.1) */
    if (L->has_target) {
        double err = py_remainder(L->target - th, 2 * M_PI);
        if (fabs(err) < 0.03) {
            if (write_state(L, 0, 0, 0, 0.0)) return -1;
        } else {
            *v_out = vmin; *w_out = copysign(rate, err);
            return 0;
        }
    }
    double c = cos(th), s = sin(th);
    double ahead = to_walls(p, x, y, c, s);
    if (ahead < p[5]) {
        double lx = -s, ly = c;
        double left = to_walls(p, x, y, lx, ly);
        /* right: the same four terms along (−lx, −ly), each as the Python spells it */
        double x0 = p[1], y0 = p[2], x1 = p[3], y1 = p[4];
        double right = min4(lx < -1e-6 ? (x1 - x) / -lx : Py_HUGE_VAL, lx > 1e-6 ? (x0 - x) / -lx : Py_HUGE_VAL,
                            ly < -1e-6 ? (y1 - y) / -ly : Py_HUGE_VAL, ly > 1e-6 ? (y0 - y) / -ly : Py_HUGE_VAL);
        double base = (py_round(th / (M_PI / 2)) + 0.0) * (M_PI / 2); /* round() is an int: no -0 */
        double target = base + (left >= right ? M_PI / 2 : -(M_PI / 2));
        if (write_state(L, 0, 0, 1, target)) return -1;
        *v_out = vmin; *w_out = copysign(rate, py_remainder(target - th, 2 * M_PI));
        return 0;
    }
    *v_out = v; *w_out = 0.0;
    return 0;
}

/* the scenario's command(t, pose): 0, or -1 with an exception set (a callback that failed) */
static int command(Leader *L, double t, double ang, double *v, double *w) {
    const double *p = L->p;
    switch (L->kind) {
    case K_ABSENT: {
        LVect pos = L->get_position(L->cp_body);
        return cmd_absent(L, t, pos.y, ang, v, w);
    }
    case K_ROOM: {
        LVect pos = L->get_position(L->cp_body);
        return cmd_room(L, t, pos.x, pos.y, ang, v, w);
    }
    case K_CRUISE:
        *v = p[0]; *w = 0.0;
        return 0;
    case K_SCURVE: /* v, amp, period, t0 */
        *v = p[0];
        *w = t < p[3] ? 0.0 : p[1] * sin(2 * M_PI * (t - p[3]) / p[2]);
        return 0;
    case K_STOPGO: /* v; switch */
        *v = bisect_right(L->sw, L->n_sw, t) % 2 == 0 ? p[0] : 0.0;
        *w = 0.0;
        return 0;
    case K_SHARP: /* v, t_turn, turn_s, t_turn2, rate, rate2 */
        *v = p[0];
        if (p[1] <= t && t < p[1] + p[2]) *w = p[4];
        else if (p[3] <= t && t < p[3] + p[2]) *w = p[5];
        else *w = 0.0;
        return 0;
    case K_RAMP: { /* lo, hi, ramp_s */
        double phase = py_fmod(t, 2 * p[2]) / p[2];
        double frac = phase <= 1 ? phase : 2 - phase;
        *v = p[0] + (p[1] - p[0]) * frac; *w = 0.0;
        return 0;
    }
    case K_LEAVING: /* v, t_leave, rate, vmax */
        if (t < p[1]) { *v = p[0]; *w = 0.0; }
        else if (t < p[1] + (M_PI / 2) / fabs(p[2])) { *v = p[0]; *w = p[2]; }
        else { *v = p[3]; *w = 0.0; }
        return 0;
    default: break;
    }
    PyObject *pose, *r;
    if (L->uses_pose) {
        LVect pos = L->get_position(L->cp_body);
        pose = Py_BuildValue("(ddd)", pos.x, pos.y, ang);
        if (pose == NULL) return -1;
    } else {
        pose = Py_NewRef(Py_None);
    }
    r = PyObject_CallFunction(L->command, "dO", t, pose);
    Py_DECREF(pose);
    if (r == NULL) return -1;
    if (!PyTuple_Check(r) || PyTuple_GET_SIZE(r) != 2) {
        PyErr_Format(PyExc_TypeError, "scenario command must return (v, w), got %R", r);
        Py_DECREF(r);
        return -1;
    }
    *v = PyFloat_AsDouble(PyTuple_GET_ITEM(r, 0));
    *w = PyFloat_AsDouble(PyTuple_GET_ITEM(r, 1));
    Py_DECREF(r);
    return PyErr_Occurred() ? -1 : 0;
}

/* World._drive_leader: speed, vel_angle (NaN: none written yet) and w in and out */
static int drive(Leader *L, double t, double *speed, double *vel_angle, double *w_last) {
    double ang = L->get_angle(L->cp_body), v_cmd, w_cmd;
    if (command(L, t, ang, &v_cmd, &w_cmd)) return -1;
    double dv = v_cmd - *speed, lim = L->accel * L->h;
    dv = dv > lim ? lim : (dv < -lim ? -lim : dv);
    *speed += dv;
    if (dv != 0.0 || ang != *vel_angle) {
        LVect vel = {*speed * cos(ang), *speed * sin(ang)};
        L->set_velocity(L->cp_body, vel);
        *vel_angle = ang;
    }
    if (w_cmd != *w_last) {
        L->set_angular_velocity(L->cp_body, w_cmd);
        *w_last = w_cmd;
    }
    return 0;
}

/* substeps k0..k1-1 of World.step_period: the state in and out; 0, or -1 with an exception set */
static int substeps(Leader *L, PyObject *core, long k0, long k1, long delay, double new_l, double new_r,
                    double *cur_l, double *cur_r, double *t, double *speed, double *vel_angle, double *w,
                    double *energy) {
    double h = L->h;
    for (long k = k0; k < k1; k++) {
        if (k == delay || k == 0) { /* step_period's `k == delay or not held` */
            if (k == delay) { *cur_l = new_l; *cur_r = new_r; }
            sf_core_hold(core, *cur_l, *cur_r, h);
        }
        *energy += sf_core_step_body(core);
        if (drive(L, *t, speed, vel_angle, w)) return -1;
        L->space_step(L->cp_space, h);
        *t += h;
    }
    return 0;
}

/* SonarPair.sensor_pose */
static void sensor_pose(const Leader *L, int i, double *sx, double *sy, double *yaw) {
    double px = L->mount[i][0], py = L->mount[i][1];
    double ang = L->get_angle(L->f_body);
    double ca = cos(ang), sa = sin(ang);
    LVect b = L->get_position(L->f_body);
    *sx = b.x + ca * px - sa * py;
    *sy = b.y + sa * px + ca * py;
    *yaw = ang + L->mount[i][2];
}

/* World.leader_faces: sonar.faces_of_box of the leader's pose, owner LEADER (0) */
static void leader_faces(const Leader *L, SfFace *o) {
    LVect c = L->get_position(L->cp_body);
    double angle = L->get_angle(L->cp_body), cx = c.x, cy = c.y;
    double co = cos(angle), s = sin(angle);
    double hl = L->half_l, hw = L->half_w;
    double lx = co * hl, ly = s * hl, wx = -s * hw, wy = co * hw;
    double Lg = 2.0 * hl, W = 2.0 * hw;
    double f[4][7] = {{cx + lx - wx, cy + ly - wy, -s, co, W, co, s},
                      {cx + lx + wx, cy + ly + wy, -co, -s, Lg, -s, co},
                      {cx - lx + wx, cy - ly + wy, s, -co, W, -co, -s},
                      {cx - lx - wx, cy - ly - wy, co, s, Lg, s, -co}};
    for (int k = 0; k < 4; k++) {
        memcpy(o[k].f, f[k], sizeof f[k]);
        o[k].owner = 0;
    }
}

/* SonarPair.cast: the module's pose, then the cast */
static int cast(Leader *L, int i, const SfFace *lf, SfEcho *e) {
    double sx, sy, yaw;
    sensor_pose(L, i, &sx, &sy, &yaw);
    return sf_sonar_cast(L->sonar, sx, sy, cos(yaw), sin(yaw), lf, 4, L->stat, L->n_stat, &L->shadow, e);
}

/* SonarPair.echo_width_us: the width [µs] (inf for none) and whether it is the leader's echo;
 * other (crosstalk) may be NULL, own_x/own_y the module's position then */
static double echo_width(const Leader *L, const SfEcho *e, double noise, double dropout_u, const SfEcho *other,
                         double own_x, double own_y, int *leader) {
    double path = 2.0 * e->range, weak = e->weak;
    int lead = e->from_leader;
    *leader = 0;
    if (other != NULL && other->has_point) {
        double cross = other->range + sf_hypot(other->px - own_x, other->py - own_y);
        if (cross < path) { path = cross; lead = other->from_leader; weak = other->weak; }
    }
    double q2 = weak * weak;
    if (dropout_u < L->dropout_prob * (1.0 + L->dropout_edge_gain * q2)) return Py_HUGE_VAL;
    if (isinf(path)) return Py_HUGE_VAL;
    double lo = 2.0 * L->min_range_m, p2 = path + 2.0 * noise * L->noise_std_m * (1.0 + L->noise_edge_gain * q2);
    path = lo > p2 ? lo : p2; /* max(p2, lo) */
    double width = path / (331.3 + 0.606 * L->temperature_c) * 1e6; /* speed_of_sound_m_s */
    if (width <= L->max_width) {
        *leader = lead;
        return width;
    }
    return Py_HUGE_VAL;
}

/* SonarPair.width_to_ticks */
static long width_to_ticks(const Leader *L, double width) {
    if (!isfinite(width)) return 0; /* NO_ECHO */
    double q = width / L->echo_tick_us;
    if (!(q < 9.2e18)) return 0; /* beyond any tick count (and beyond max_ticks) */
    long ticks = (long)q; /* int(): toward zero */
    if (ticks > L->max_ticks || ticks <= 0) return 0;
    return ticks;
}

/* CPython's m_remainder (math.remainder) */
static double py_remainder(double x, double y) {
    if (isfinite(x) && isfinite(y)) {
        double absx, absy, c, m, r;
        if (y == 0.0) return NAN;
        absx = fabs(x);
        absy = fabs(y);
        m = fmod(absx, absy);
        c = absy - m;
        if (m < c) r = m;
        else if (m > c) r = -c;
        else r = m - 2.0 * fmod(0.5 * (absx - m), absy); /* half-way: the even multiple */
        return copysign(1.0, x) * r;
    }
    if (isnan(x)) return x;
    if (isnan(y)) return y;
    if (isinf(x)) return NAN;
    return x;
}

/* The period's draws from the env's Generator, as World.step_period makes them: noise =
 * standard_normal(2), drop = random(2), then (latency jitter) uniform(lo, hi) — the functions
 * numpy's Generator calls for these, on its bit generator (the capsule); the same stream. */
static bitgen_t *bitgen_of(PyObject *capsule) {
    bitgen_t *b = PyCapsule_GetPointer(capsule, "BitGenerator");
    if (b == NULL && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "a null BitGenerator capsule");
    return b;
}

/* CPython's round(x) for a double (round half to even), then int(): x finite */
static long py_round_long(double x) {
    double r = round(x);
    if (fabs(x - trunc(x)) == 0.5) r = 2.0 * round(x / 2.0); /* half-way: the even neighbour */
    return (long)r;
}

static void draw(bitgen_t *bg, double jitter_lo, double jitter_hi, int jitter, double h, long *delay,
                 double noise[2], double drop[2]) {
    noise[0] = random_standard_normal(bg);
    noise[1] = random_standard_normal(bg);
    drop[0] = random_standard_uniform(bg);
    drop[1] = random_standard_uniform(bg);
    if (jitter) /* int(round(rng.uniform(lo, hi) / h)) if hi > 0 else 0 */
        *delay = jitter_hi > 0 ? py_round_long(random_uniform(bg, jitter_lo, jitter_hi - jitter_lo) / h) : 0;
}

/* ------------------------------------------------------------------------------------------ */

static int Leader_init(Leader *L, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"body", "space", "addresses", "h", "accel", "kind", "params", "command", "uses_pose",
                             NULL};
    PyObject *body, *space, *addresses, *params, *cmd;
    const char *kind;
    double h, accel;
    int uses_pose;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOddsOOp", kwlist, &body, &space, &addresses, &h, &accel, &kind,
                                     &params, &cmd, &uses_pose))
        return -1;
    unsigned long long a[7];
    if (!PyTuple_Check(addresses) || PyTuple_GET_SIZE(addresses) != 7) {
        PyErr_SetString(PyExc_TypeError, "Leader: addresses must be a tuple of 7 ints (cpBody, cpSpace, cpSpaceStep, "
                                         "cpBodyGetAngle, cpBodyGetPosition, cpBodySetVelocity, cpBodySetAngularVelocity)");
        return -1;
    }
    for (int i = 0; i < 7; i++) {
        a[i] = PyLong_AsUnsignedLongLong(PyTuple_GET_ITEM(addresses, i));
        if (PyErr_Occurred()) return -1;
        if (a[i] == 0) {
            PyErr_Format(PyExc_ValueError, "Leader: address %d is null", i);
            return -1;
        }
    }
    if (!(h > 0.0) || !isfinite(h)) {
        PyErr_Format(PyExc_ValueError, "Leader: h must be positive and finite, got %g", h);
        return -1;
    }
    int k = -1;
    for (int i = 0; i < K_COUNT; i++)
        if (strcmp(kind, KIND_NAMES[i]) == 0) k = i;
    if (k < 0) {
        PyErr_Format(PyExc_ValueError, "Leader: unknown kind %s (callback, cruise, s_curve, stop_and_go, sharp_turn, "
                                       "speed_ramp, leaving_cones)", kind);
        return -1;
    }
    PyObject *seq = PySequence_Fast(params, "Leader: params must be a sequence of floats");
    if (seq == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    int want = KIND_PARAMS[k];
    if ((want >= 0 && n != want) || (want < 0 && n < -want)) {
        PyErr_Format(PyExc_ValueError, "Leader: kind %s takes %s%d params, got %zd", kind, want < 0 ? "at least " : "",
                     want < 0 ? -want : want, n);
        Py_DECREF(seq);
        return -1;
    }
    Py_ssize_t n_fixed = want < 0 ? -want : n; /* the params before the switch times */
    double *sw = NULL;
    if (want < 0 && n > n_fixed) {
        sw = PyMem_Malloc(sizeof(double) * (size_t)(n - n_fixed));
        if (sw == NULL) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    }
    double p[7] = {0};
    for (Py_ssize_t i = 0; i < n; i++) {
        double x = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (PyErr_Occurred()) { PyMem_Free(sw); Py_DECREF(seq); return -1; }
        if (i >= n_fixed) sw[i - n_fixed] = x;
        else p[i] = x;
    }
    Py_DECREF(seq);
    if ((k == K_CALLBACK || k == K_ABSENT || k == K_ROOM) && !PyCallable_Check(cmd)) {
        PyMem_Free(sw);
        PyErr_Format(PyExc_TypeError, "Leader: kind %s needs a callable command(t, pose)", kind);
        return -1;
    }
    PyObject *scen = NULL; /* the scenario whose state the command keeps: the bound method's object */
    if (k == K_ABSENT || k == K_ROOM) {
        scen = PyObject_GetAttrString(cmd, "__self__");
        if (scen == NULL) {
            PyMem_Free(sw);
            PyErr_Format(PyExc_TypeError, "Leader: kind %s needs the scenario's bound command", kind);
            return -1;
        }
    }
    Py_XSETREF(L->scenario, scen);
    Py_INCREF(body); Py_XSETREF(L->body, body);
    Py_INCREF(space); Py_XSETREF(L->space, space);
    Py_INCREF(cmd); Py_XSETREF(L->command, cmd);
    PyMem_Free(L->sw);
    L->sw = sw;
    L->n_sw = want < 0 ? n - n_fixed : 0;
    memcpy(L->p, p, sizeof p);
    L->kind = k;
    L->uses_pose = uses_pose;
    L->h = h;
    L->accel = accel;
    L->cp_body = (void *)(uintptr_t)a[0];
    L->cp_space = (void *)(uintptr_t)a[1];
    L->space_step = (space_step_fn)(uintptr_t)a[2];
    L->get_angle = (lget_double_fn)(uintptr_t)a[3];
    L->get_position = (lget_vect_fn)(uintptr_t)a[4];
    L->set_velocity = (lset_vect_fn)(uintptr_t)a[5];
    L->set_angular_velocity = (lset_double_fn)(uintptr_t)a[6];
    return read_state(L);
}

static int Leader_traverse(Leader *L, visitproc visit, void *arg) {
    Py_VISIT(L->sonar);
    Py_VISIT(L->shadow.space);
    Py_VISIT(L->body);
    Py_VISIT(L->space);
    Py_VISIT(L->command);
    Py_VISIT(L->scenario);
    return 0;
}

static int Leader_clear(Leader *L) {
    Py_CLEAR(L->sonar);
    Py_CLEAR(L->shadow.space);
    Py_CLEAR(L->body);
    Py_CLEAR(L->space);
    Py_CLEAR(L->command);
    Py_CLEAR(L->scenario);
    return 0;
}

static void Leader_dealloc(Leader *L) {
    PyObject_GC_UnTrack(L);
    Leader_clear(L);
    PyMem_Free(L->sw);
    PyMem_Free(L->stat);
    Py_TYPE(L)->tp_free((PyObject *)L);
}

/* run(core, k0, k1, delay, new_l, new_r, cur_l, cur_r, t, speed, vel_angle, w, energy):
 * substeps k0..k1-1 of World.step_period (the sonar fires between calls) */
static PyObject *Leader_run(Leader *L, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 13) {
        PyErr_Format(PyExc_TypeError, "run(core, k0, k1, delay, new_l, new_r, cur_l, cur_r, t, speed, vel_angle, w, "
                                      "energy) takes 13 arguments, got %zd", nargs);
        return NULL;
    }
    if (L->cp_body == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Leader: not initialised");
        return NULL;
    }
    PyObject *core = args[0];
    if (sf_core_check_bound(core) || read_state(L)) return NULL;
    long k0 = PyLong_AsLong(args[1]), k1 = PyLong_AsLong(args[2]), delay = PyLong_AsLong(args[3]);
    double d[9];
    for (int i = 0; i < 9; i++) d[i] = PyFloat_AsDouble(args[4 + i]);
    if (PyErr_Occurred()) return NULL;
    double new_l = d[0], new_r = d[1], cur_l = d[2], cur_r = d[3], t = d[4], speed = d[5], vel_angle = d[6],
           w = d[7], energy = d[8];
    if (substeps(L, core, k0, k1, delay, new_l, new_r, &cur_l, &cur_r, &t, &speed, &vel_angle, &w, &energy))
        return NULL;
    return Py_BuildValue("(ddddddd)", energy, cur_l, cur_r, t, speed, vel_angle, w);
}

static int read_doubles(PyObject *o, double *out, Py_ssize_t n, const char *what) {
    PyObject *seq = PySequence_Fast(o, what);
    if (seq == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, n, PySequence_Fast_GET_SIZE(seq));
        Py_DECREF(seq);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (PyErr_Occurred()) { Py_DECREF(seq); return -1; }
    }
    Py_DECREF(seq);
    return 0;
}

/* set_sonar(sonar, follower_cp_body, mounts, leader_half, static_faces, query, filter, signal,
 * max_ticks, together, substeps): what period() needs of the sonar (World._compiled_period) */
static PyObject *Leader_set_sonar(Leader *L, PyObject *args) {
    PyObject *sonar, *mounts, *half, *faces, *filter, *signal;
    unsigned long long fbody, query;
    long max_ticks;
    int together, n_sub;
    if (!PyArg_ParseTuple(args, "OKOOOKOOlpi", &sonar, &fbody, &mounts, &half, &faces, &query, &filter, &signal,
                          &max_ticks, &together, &n_sub))
        return NULL;
    if (sf_sonar_check(sonar)) return NULL;
    if (!fbody || !query) {
        PyErr_SetString(PyExc_ValueError, "set_sonar: a null cpBody or cpSpaceSegmentQueryFirst address");
        return NULL;
    }
    if (n_sub < 2 || n_sub % 2) {
        PyErr_Format(PyExc_ValueError, "set_sonar: substeps must be even and >= 2, got %d", n_sub);
        return NULL;
    }
    double m[6], hh[2], fl[3];
    if (read_doubles(mounts, m, 6, "set_sonar: mounts (x0, y0, yaw0, x1, y1, yaw1)") ||
        read_doubles(half, hh, 2, "set_sonar: leader_half (half length, half width)") ||
        read_doubles(filter, fl, 3, "set_sonar: filter (group, categories, mask)"))
        return NULL;
    Leader sig; /* read whole before anything of L changes */
    if (sf_read_fields(signal, SIGNAL_FIELDS, sizeof SIGNAL_FIELDS / sizeof *SIGNAL_FIELDS, &sig, "set_sonar: signal"))
        return NULL;
    PyObject *seq = PySequence_Fast(faces, "set_sonar: static_faces must be a sequence of face tuples");
    if (seq == NULL) return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    SfFace *stat = PyMem_Malloc(sizeof(SfFace) * (size_t)(n ? n : 1));
    if (stat == NULL) { Py_DECREF(seq); return PyErr_NoMemory(); }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *face = PySequence_Fast_GET_ITEM(seq, i);
        if (!PyTuple_Check(face) || PyTuple_GET_SIZE(face) != 8) {
            PyErr_Format(PyExc_TypeError, "set_sonar: a face must be a tuple (x0, y0, ex, ey, length, nx, ny, "
                                          "owner), got %R", face);
            goto fail;
        }
        for (int k = 0; k < 7; k++) stat[i].f[k] = PyFloat_AsDouble(PyTuple_GET_ITEM(face, k));
        stat[i].owner = PyLong_AsLong(PyTuple_GET_ITEM(face, 7));
        if (PyErr_Occurred()) goto fail;
    }
    Py_DECREF(seq);
    for (int i = 0; i < 2; i++)
        for (int k = 0; k < 3; k++) L->mount[i][k] = m[3 * i + k];
    L->half_l = hh[0];
    L->half_w = hh[1];
    PyMem_Free(L->stat);
    L->stat = stat;
    L->n_stat = n;
    Py_INCREF(sonar);
    Py_XSETREF(L->sonar, sonar);
    L->f_body = (void *)(uintptr_t)fbody;
    Py_XINCREF(L->space);
    Py_XSETREF(L->shadow.space, L->space);
    L->shadow.fn = NULL;
    L->shadow.cp_space = L->cp_space;
    L->shadow.query = (void *)(uintptr_t)query;
    L->shadow.group = (uintptr_t)fl[0];
    L->shadow.categories = (unsigned int)fl[1];
    L->shadow.mask = (unsigned int)fl[2];
    L->dropout_prob = sig.dropout_prob;
    L->dropout_edge_gain = sig.dropout_edge_gain;
    L->noise_edge_gain = sig.noise_edge_gain;
    L->min_range_m = sig.min_range_m;
    L->echo_tick_us = sig.echo_tick_us;
    L->temperature_c = sig.temperature_c;
    L->noise_std_m = sig.noise_std_m;
    L->max_ticks = max_ticks;
    L->max_width = (double)(max_ticks + 1) * sig.echo_tick_us; /* (max_ticks + 1) * echo_tick_us */
    L->together = together;
    L->substeps = n_sub;
    Py_RETURN_NONE;
fail:
    PyMem_Free(stat);
    Py_DECREF(seq);
    return NULL;
}

typedef SfPeriod PeriodOut;

/* World.step_period after its draws: the sonar and the substeps; the state in and out */
static int run_period(Leader *L, PyObject *core, const double noise[2], const double drop[2], long delay,
                      double new_l, double new_r, double *p_cur_l, double *p_cur_r, double *p_t, double *p_speed,
                      double *p_va, double *p_w, PeriodOut *out) {
    double cur_l = *p_cur_l, cur_r = *p_cur_r, t = *p_t, speed = *p_speed, va = *p_va, w = *p_w;
    double widths[2] = {Py_HUGE_VAL, Py_HUGE_VAL}, energy = 0.0;
    int leader[2] = {0, 0}, visible = 0;
    long half = L->substeps / 2;
    if (delay > half) delay = half;
    SfFace lf[4];
    SfEcho e[2];
    if (L->together) {
        leader_faces(L, lf);
        if (cast(L, 0, lf, &e[0]) || cast(L, 1, lf, &e[1])) return -1;
        for (int i = 0; i < 2; i++) {
            double sx, sy, yaw;
            sensor_pose(L, i, &sx, &sy, &yaw);
            widths[i] = echo_width(L, &e[i], noise[i], drop[i], &e[1 - i], sx, sy, &leader[i]);
        }
        visible = e[0].sees || e[1].sees;
        if (substeps(L, core, 0, L->substeps, delay, new_l, new_r, &cur_l, &cur_r, &t, &speed, &va, &w, &energy))
            return -1;
    } else {
        for (int i = 0; i < 2; i++) {
            leader_faces(L, lf);
            if (cast(L, i, lf, &e[i])) return -1;
            widths[i] = echo_width(L, &e[i], noise[i], drop[i], NULL, 0.0, 0.0, &leader[i]);
            visible = visible || e[i].sees;
            long k0 = i == 0 ? 0 : half, k1 = i == 0 ? half : L->substeps;
            if (substeps(L, core, k0, k1, delay, new_l, new_r, &cur_l, &cur_r, &t, &speed, &va, &w, &energy))
                return -1;
        }
    }
    for (int i = 0; i < 2; i++) {
        out->ticks[i] = width_to_ticks(L, widths[i]);
        out->widths[i] = widths[i];
        out->echo[i] = leader[i] && out->ticks[i] != 0;
    }
    out->visible = visible;
    out->energy = energy;
    *p_cur_l = cur_l; *p_cur_r = cur_r; *p_t = t; *p_speed = speed; *p_va = va; *p_w = w;
    return 0;
}

int sf_leader_period(PyObject *leader, PyObject *core, PyObject *capsule, double lo, double hi, int jitter,
                     long delay, double new_l, double new_r, double state[6], SfPeriod *out) {
    Leader *L = (Leader *)leader;
    if (L->cp_body == NULL || L->sonar == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Leader.period: set_sonar() first");
        return -1;
    }
    if (read_state(L)) return -1;
    bitgen_t *bg = bitgen_of(capsule);
    if (bg == NULL) return -1;
    double noise[2], drop[2];
    draw(bg, lo, hi, jitter, L->h, &delay, noise, drop);
    return run_period(L, core, noise, drop, delay, new_l, new_r, &state[0], &state[1], &state[2], &state[3],
                      &state[4], &state[5], out);
}

int sf_leader_check(PyObject *o) {
    if (!PyObject_TypeCheck(o, &LeaderType)) {
        PyErr_Format(PyExc_TypeError, "a sonarfollow.envs._core.Leader is needed, got %.80s", Py_TYPE(o)->tp_name);
        return -1;
    }
    return 0;
}

/* period(core, bitgen, jitter_lo, jitter_hi, jitter, delay, duty_l, duty_r, cur_l, cur_r, t,
 * speed, vel_angle, w) -> (tick0, tick1, width0, width1, echo0, echo1, in_beam, energy, cur_l,
 * cur_r, t, speed, vel_angle, w): World.step_period — its draws from the env's Generator (the
 * bit generator's capsule), the sonar and the substeps */
static PyObject *Leader_period(Leader *L, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 14) {
        PyErr_Format(PyExc_TypeError, "period(core, bitgen, jitter_lo, jitter_hi, jitter, delay, duty_l, duty_r, "
                                      "cur_l, cur_r, t, speed, vel_angle, w) takes 14 arguments, got %zd", nargs);
        return NULL;
    }
    if (L->cp_body == NULL || L->sonar == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Leader.period: set_sonar() first");
        return NULL;
    }
    PyObject *core = args[0];
    if (sf_core_check_bound(core) || read_state(L)) return NULL;
    bitgen_t *bg = bitgen_of(args[1]);
    if (bg == NULL) return NULL;
    double lo = PyFloat_AsDouble(args[2]), hi = PyFloat_AsDouble(args[3]);
    int jitter = PyObject_IsTrue(args[4]);
    long delay = PyLong_AsLong(args[5]);
    double d[8];
    for (int i = 0; i < 8; i++) d[i] = PyFloat_AsDouble(args[6 + i]);
    if (PyErr_Occurred()) return NULL;
    double noise[2], drop[2];
    draw(bg, lo, hi, jitter, L->h, &delay, noise, drop);
    PeriodOut o;
    if (run_period(L, core, noise, drop, delay, d[0], d[1], &d[2], &d[3], &d[4], &d[5], &d[6], &d[7], &o))
        return NULL;
    return Py_BuildValue("(llddNNNddddddd)", o.ticks[0], o.ticks[1], o.widths[0], o.widths[1],
                         PyBool_FromLong(o.echo[0]), PyBool_FromLong(o.echo[1]), PyBool_FromLong(o.visible),
                         o.energy, d[2], d[3], d[4], d[5], d[6], d[7]);
}

/* set_truth(nose_m, cpBodyGetVelocity, cpBodyGetAngularVelocity): what truth() needs */
static PyObject *Leader_set_truth(Leader *L, PyObject *args) {
    double nose;
    unsigned long long gv, gw;
    if (!PyArg_ParseTuple(args, "dKK", &nose, &gv, &gw)) return NULL;
    if (!gv || !gw) {
        PyErr_SetString(PyExc_ValueError, "set_truth: a null accessor address");
        return NULL;
    }
    L->nose = nose;
    L->get_velocity = (lget_vect_fn)(uintptr_t)gv;
    L->get_angular_velocity = (lget_double_fn)(uintptr_t)gw;
    Py_RETURN_NONE;
}

/* truth() -> (gap, bearing, follower_pose, leader_pose, follower_velocity, leader_velocity):
 * World.gap_and_bearing, follower_pose, leader_pose, body_velocity and leader_velocity */
int sf_leader_truth(PyObject *leader, double o[14]) {
    Leader *L = (Leader *)leader;
    if (L->cp_body == NULL || L->f_body == NULL || L->get_velocity == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Leader.truth: set_sonar() and set_truth() first");
        return -1;
    }
    void *fb = L->f_body, *lb = L->cp_body;
    LVect fp = L->get_position(fb), lp = L->get_position(lb);
    double fth = L->get_angle(fb), lth = L->get_angle(lb);
    /* gap_and_bearing */
    double bx = fp.x + L->nose * cos(fth), by = fp.y + L->nose * sin(fth);
    double dx = bx - lp.x, dy = by - lp.y;
    double c = cos(lth), s = sin(lth);
    double u = fabs(c * dx + s * dy) - L->half_l;
    double v = fabs(c * dy - s * dx) - L->half_w;
    double gap;
    if (u > 0.0 || v > 0.0) {
        double mu = 0.0 > u ? 0.0 : u, mv = 0.0 > v ? 0.0 : v; /* max(u, 0.0), max(v, 0.0) */
        gap = sf_hypot(mu, mv);
    } else {
        gap = v > u ? v : u; /* max(u, v) */
    }
    double bearing = py_remainder(sf_atan2(-dy, -dx) - fth, 2 * M_PI);
    /* body_velocity */
    LVect fv = L->get_velocity(fb);
    double ca = cos(fth), sa = sin(fth);
    double bvx = ca * fv.x + sa * fv.y, bvy = -sa * fv.x + ca * fv.y, bw = L->get_angular_velocity(fb);
    LVect lv = L->get_velocity(lb);
    double lw = L->get_angular_velocity(lb);
    double v14[14] = {gap, bearing, fp.x, fp.y, fth, lp.x, lp.y, lth, bvx, bvy, bw, lv.x, lv.y, lw};
    memcpy(o, v14, sizeof v14);
    return 0;
}

static PyObject *Leader_truth(Leader *L, PyObject *Py_UNUSED(ignored)) {
    double o[14];
    if (sf_leader_truth((PyObject *)L, o)) return NULL;
    return Py_BuildValue("(dd(ddd)(ddd)(ddd)(ddd))", o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9], o[10],
                         o[11], o[12], o[13]);
}

/* draws(capsule, jitter_lo, jitter_hi, jitter, delay) -> (noise0, noise1, drop0, drop1, delay):
 * the period's draws made in C (World.step_period's, for the test against numpy's) */
static PyObject *Leader_draws(Leader *L, PyObject *args) {
    PyObject *cap;
    double lo, hi;
    int jitter;
    long delay;
    if (!PyArg_ParseTuple(args, "Oddpl", &cap, &lo, &hi, &jitter, &delay)) return NULL;
    bitgen_t *bg = bitgen_of(cap);
    if (bg == NULL) return NULL;
    double noise[2], drop[2];
    draw(bg, lo, hi, jitter, L->h, &delay, noise, drop);
    return Py_BuildValue("(ddddl)", noise[0], noise[1], drop[0], drop[1], delay);
}

static PyObject *Leader_command(Leader *L, PyObject *args) {
    double t, ang, v, w;
    if (!PyArg_ParseTuple(args, "dd", &t, &ang)) return NULL;
    if (read_state(L) || command(L, t, ang, &v, &w)) return NULL;
    return Py_BuildValue("(dd)", v, w);
}

static PyMethodDef Leader_methods[] = {
    {"run", (PyCFunction)(void (*)(void))Leader_run, METH_FASTCALL,
     "run(core, k0, k1, delay, new_l, new_r, cur_l, cur_r, t, speed, vel_angle, w, energy) -> "
     "(energy, cur_l, cur_r, t, speed, vel_angle, w): substeps k0..k1-1 of World.step_period"},
    {"set_sonar", (PyCFunction)Leader_set_sonar, METH_VARARGS,
     "set_sonar(sonar, follower_cp_body, mounts, leader_half, static_faces, query, filter, signal, max_ticks, "
     "together, substeps): what period() needs of the sonar"},
    {"period", (PyCFunction)(void (*)(void))Leader_period, METH_FASTCALL,
     "period(core, bitgen, jitter_lo, jitter_hi, jitter, delay, duty_l, duty_r, cur_l, cur_r, t, speed, vel_angle, "
     "w) -> "
     "(tick0, tick1, width0, width1, echo0, echo1, in_beam, energy, cur_l, cur_r, t, speed, vel_angle, w)"},
    {"set_truth", (PyCFunction)Leader_set_truth, METH_VARARGS,
     "set_truth(nose_m, cpBodyGetVelocity, cpBodyGetAngularVelocity): what truth() needs"},
    {"truth", (PyCFunction)Leader_truth, METH_NOARGS,
     "truth() -> (gap, bearing, follower_pose, leader_pose, follower_velocity, leader_velocity)"},
    {"draws", (PyCFunction)Leader_draws, METH_VARARGS,
     "draws(bitgen_capsule, jitter_lo, jitter_hi, jitter, delay) -> (noise0, noise1, drop0, drop1, delay)"},
    {"command", (PyCFunction)Leader_command, METH_VARARGS,
     "command(t, angle) -> (v, w): the scenario's command (a callback reads the pose from the body)"},
    {NULL}};

static PyTypeObject LeaderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "sonarfollow.envs._core.Leader",
    .tp_doc = "The scripted leader's drive and the world's substep loop compiled (World._drive_leader and "
              "World.step_period are the reference)",
    .tp_basicsize = sizeof(Leader),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Leader_init,
    .tp_dealloc = (destructor)Leader_dealloc,
    .tp_traverse = (traverseproc)Leader_traverse,
    .tp_clear = (inquiry)Leader_clear,
    .tp_methods = Leader_methods,
};

/* the transcribed math functions, for the tests against CPython's own */
static PyObject *mod_hypot(PyObject *m, PyObject *args) {
    double x, y;
    if (!PyArg_ParseTuple(args, "dd", &x, &y)) return NULL;
    return PyFloat_FromDouble(sf_hypot(x, y));
}

static PyObject *mod_remainder(PyObject *m, PyObject *args) {
    double x, y;
    if (!PyArg_ParseTuple(args, "dd", &x, &y)) return NULL;
    return PyFloat_FromDouble(py_remainder(x, y));
}

static PyObject *mod_atan2(PyObject *m, PyObject *args) {
    double y, x;
    if (!PyArg_ParseTuple(args, "dd", &y, &x)) return NULL;
    return PyFloat_FromDouble(sf_atan2(y, x));
}

static PyMethodDef module_functions[] = {
    {"hypot", mod_hypot, METH_VARARGS, "hypot(x, y): math.hypot's algorithm, as the compiled code runs it"},
    {"remainder", mod_remainder, METH_VARARGS, "remainder(x, y): math.remainder's, as the compiled code runs it"},
    {"atan2", mod_atan2, METH_VARARGS, "atan2(y, x): math.atan2's, as the compiled code runs it"},
    {NULL, NULL, 0, NULL}};

int sf_leader_add(PyObject *m) {
    if (PyModule_AddFunctions(m, module_functions) < 0) return -1;
    return PyModule_AddType(m, &LeaderType); /* readies the type and adds it as "Leader" */
}
