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

typedef struct { double x, y; } LVect; /* cpVect */
typedef LVect (*lget_vect_fn)(void *);
typedef double (*lget_double_fn)(void *);
typedef void (*lset_vect_fn)(void *, LVect);
typedef void (*lset_double_fn)(void *, double);
typedef void (*space_step_fn)(void *, double);

enum { K_CALLBACK, K_CRUISE, K_SCURVE, K_STOPGO, K_SHARP, K_RAMP, K_LEAVING, K_COUNT };
static const char *const KIND_NAMES[K_COUNT] = {"callback", "cruise", "s_curve", "stop_and_go", "sharp_turn",
                                                "speed_ramp", "leaving_cones"};
/* the number of parameters each kind takes (stop_and_go: v, then its switch times) */
static const int KIND_PARAMS[K_COUNT] = {0, 1, 4, -1, 6, 3, 4};

typedef struct {
    PyObject_HEAD
    PyObject *body, *space, *command; /* kept alive: the leader Body, the Space, the callback */
    int uses_pose;
    void *cp_body, *cp_space;
    space_step_fn space_step;
    lget_double_fn get_angle;
    lget_vect_fn get_position;
    lset_vect_fn set_velocity;
    lset_double_fn set_angular_velocity;
    double h, accel;
    int kind;
    double p[6];
    double *sw; /* stop_and_go's switch times */
    Py_ssize_t n_sw;
} Leader;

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

/* the scenario's command(t, pose): 0, or -1 with an exception set (a callback that failed) */
static int command(Leader *L, double t, double ang, double *v, double *w) {
    const double *p = L->p;
    switch (L->kind) {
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
    if ((want >= 0 && n != want) || (want < 0 && n < 1)) {
        PyErr_Format(PyExc_ValueError, "Leader: kind %s takes %s%d params, got %zd", kind, want < 0 ? "at least " : "",
                     want < 0 ? 1 : want, n);
        Py_DECREF(seq);
        return -1;
    }
    double *sw = NULL;
    if (k == K_STOPGO && n > 1) {
        sw = PyMem_Malloc(sizeof(double) * (size_t)(n - 1));
        if (sw == NULL) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    }
    double p[6] = {0};
    for (Py_ssize_t i = 0; i < n; i++) {
        double x = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (PyErr_Occurred()) { PyMem_Free(sw); Py_DECREF(seq); return -1; }
        if (k == K_STOPGO && i > 0) sw[i - 1] = x;
        else p[i] = x;
    }
    Py_DECREF(seq);
    if (k == K_CALLBACK && !PyCallable_Check(cmd)) {
        PyMem_Free(sw);
        PyErr_SetString(PyExc_TypeError, "Leader: kind callback needs a callable command(t, pose)");
        return -1;
    }
    Py_INCREF(body); Py_XSETREF(L->body, body);
    Py_INCREF(space); Py_XSETREF(L->space, space);
    Py_INCREF(cmd); Py_XSETREF(L->command, cmd);
    PyMem_Free(L->sw);
    L->sw = sw;
    L->n_sw = k == K_STOPGO ? n - 1 : 0;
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
    return 0;
}

static int Leader_traverse(Leader *L, visitproc visit, void *arg) {
    Py_VISIT(L->body);
    Py_VISIT(L->space);
    Py_VISIT(L->command);
    return 0;
}

static int Leader_clear(Leader *L) {
    Py_CLEAR(L->body);
    Py_CLEAR(L->space);
    Py_CLEAR(L->command);
    return 0;
}

static void Leader_dealloc(Leader *L) {
    PyObject_GC_UnTrack(L);
    Leader_clear(L);
    PyMem_Free(L->sw);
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
    if (sf_core_check_bound(core)) return NULL;
    long k0 = PyLong_AsLong(args[1]), k1 = PyLong_AsLong(args[2]), delay = PyLong_AsLong(args[3]);
    double d[9];
    for (int i = 0; i < 9; i++) d[i] = PyFloat_AsDouble(args[4 + i]);
    if (PyErr_Occurred()) return NULL;
    double new_l = d[0], new_r = d[1], cur_l = d[2], cur_r = d[3], t = d[4], speed = d[5], vel_angle = d[6],
           w = d[7], energy = d[8];
    double h = L->h;
    for (long k = k0; k < k1; k++) {
        if (k == delay || k == 0) { /* step_period's `k == delay or not held` */
            if (k == delay) { cur_l = new_l; cur_r = new_r; }
            sf_core_hold(core, cur_l, cur_r, h);
        }
        energy += sf_core_step_body(core);
        if (drive(L, t, &speed, &vel_angle, &w)) return NULL;
        L->space_step(L->cp_space, h);
        t += h;
    }
    return Py_BuildValue("(ddddddd)", energy, cur_l, cur_r, t, speed, vel_angle, w);
}

static PyObject *Leader_command(Leader *L, PyObject *args) {
    double t, ang, v, w;
    if (!PyArg_ParseTuple(args, "dd", &t, &ang)) return NULL;
    if (command(L, t, ang, &v, &w)) return NULL;
    return Py_BuildValue("(dd)", v, w);
}

static PyMethodDef Leader_methods[] = {
    {"run", (PyCFunction)(void (*)(void))Leader_run, METH_FASTCALL,
     "run(core, k0, k1, delay, new_l, new_r, cur_l, cur_r, t, speed, vel_angle, w, energy) -> "
     "(energy, cur_l, cur_r, t, speed, vel_angle, w): substeps k0..k1-1 of World.step_period"},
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

int sf_leader_add(PyObject *m) {
    if (PyType_Ready(&LeaderType) < 0) return -1;
    Py_INCREF(&LeaderType);
    if (PyModule_AddObject(m, "Leader", (PyObject *)&LeaderType) < 0) {
        Py_DECREF(&LeaderType);
        return -1;
    }
    return 0;
}
