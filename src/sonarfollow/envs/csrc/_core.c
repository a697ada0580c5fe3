/* sonarfollow.envs._core — the follower's physics step compiled: robot.hold, robot.substep and
 * motor.Drive.currents, and the world-frame wrapping of World.step_period, transcribed from the
 * Python reference (envs/robot.py: PyCore, hold, substep; envs/motor.py: Drive) operation for
 * operation, so that every result is the same IEEE double, bit for bit:
 *
 *   - the same operations in the same order (every expression keeps the Python's association);
 *   - built with -ffp-contract=off and without fast-math (no fused multiply-adds, no
 *     reassociation) and -fno-builtin-sin/-cos (no sincos fusion): the very libm cos and sin
 *     that Python's math module calls;
 *   - Python's min/max/abs/conditionals spelt out with their exact semantics (signed zeros).
 *
 * The Python code is the readable reference; tests/envs/test_core.py holds the two equal on
 * random states, and tests/envs/test_golden.py the env to its recorded trajectories.
 *
 * Core.bind() takes the follower's cpBody and the addresses of five Chipmunk accessors (what
 * pymunk's Body properties call through cffi), so that step_body() reads the body's velocity
 * and angle and writes its force and torque without a Python frame per access.
 */
#include "_core.h"

#include <math.h>
#include <stdint.h>

typedef struct { double x, y; } Vect; /* Chipmunk's cpVect (cpFloat is double in pymunk) */
typedef Vect (*get_vect_fn)(void *);
typedef double (*get_double_fn)(void *);
typedef void (*set_vect_fn)(void *, Vect);
typedef void (*set_double_fn)(void *, double);

typedef struct { /* the fields of robot.Params and its motor.Drive, by their Python names (read by name) */
    double mass_kg, inertia, r, c, a, b, j_side, traction_n, lateral_rear_n, lateral_front_n, axle_nm, slip_angle_rad;
    long iterations;
    double battery_v, battery_r_ohm, torque_per_amp[2], torque_per_amp_back[2], emf[2], resistance_ohm[2];
    double current_limit_a, deadband_duty;
    int coast;
    double sor, tol2, back_drive_min_rad_s; /* robot.Solver: the reference's constants, passed in */
} Params;

typedef struct { double il, ir, vt, ib; int sl, sr; } Currents;

typedef struct {  /* robot.Held, and the h it was computed for */
    double h, dl, dr, cl, cr, cl_back, cr_back;
    double side[2][3][3]; /* [side][unsaturated, saturated, unsaturated back-driven][J_eff, 1/J_eff, traction mass] */
    double bt, blb, blf, bax, w_lb, w_lf;
} Held;

typedef struct {
    PyObject_HEAD
    Params p;
    Held k;
    int held;
    double wl, wr, imp[6];
    int end_valid; /* end holds the currents at the end of the last step, for this held pair */
    Currents end;
    PyObject *body; /* the pymunk Body bound (kept alive), its cpBody and the accessors */
    void *cp_body;
    get_vect_fn get_velocity;
    get_double_fn get_angle, get_angular_velocity;
    set_vect_fn set_force;
    set_double_fn set_torque;
} Core;

static PyTypeObject CoreType;

/* Python's min(hi, x) then max(lo, x): min returns its first argument unless the second is
 * smaller, max unless the second is larger. */
static inline double py_clip(double x, double lim) {
    double t = (x < lim) ? x : lim;
    return (t > -lim) ? t : -lim;
}

/* n = b if n > b else (-b if n < -b else n) */
static inline double clamp_cond(double n, double b) { return n > b ? b : (n < -b ? -b : n); }

static inline double effective_duty(const Params *p, double duty) {
    return (-p->deadband_duty < duty && duty < p->deadband_duty) ? 0.0 : duty;
}

/* motor.Drive.currents */
static void currents(const Params *p, double dl, double dr, double wl, double wr, Currents *o) {
    double rl = p->resistance_ohm[0], rr = p->resistance_ohm[1], el = p->emf[0], er = p->emf[1];
    if (p->coast) {
        el = (dl != 0.0) ? el * wl : 0.0;
        er = (dr != 0.0) ? er * wr : 0.0;
    } else {
        el = el * wl;
        er = er * wr;
    }
    double a = dl * dl / rl + dr * dr / rr;
    double b = dl * el / rl + dr * er / rr;
    double vt = (p->battery_v + p->battery_r_ohm * b) / (1.0 + p->battery_r_ohm * a);
    double il = (dl * vt - el) / rl;
    double ir = (dr * vt - er) / rr;
    double lim = p->current_limit_a;
    int sl = (il > lim || il < -lim) && dl != 0.0;
    int sr = (ir > lim || ir < -lim) && dr != 0.0;
    if (!(sl || sr)) {
        o->il = il; o->ir = ir; o->sl = sl; o->sr = sr; o->vt = vt; o->ib = dl * il + dr * ir;
        return;
    }
    /* Drive.currents: the saturated sides chopped to the limit draw (R i + E) i, V_t from the
     * quadratic; a side that would need the other sign of voltage is shorted (i = -E/R); again
     * while holding one pushes the other past the limit */
    int short_l = 0, short_r = 0, free_l = 1, free_r = 1;
    double p_sat = 0.0;
    for (int pass = 0; pass < 3; pass++) {
        p_sat = 0.0;
        a = 0.0;
        b = 0.0;
        if (sl) {
            il = py_clip(il, lim);
            double vm = rl * il + el;
            if (vm * dl < 0.0) {
                sl = 0;
                short_l = 1;
                il = -el / rl;
            } else {
                p_sat = vm * il;
            }
        } else if (!short_l) {
            a = dl * dl / rl;
            b = dl * el / rl;
        }
        if (sr) {
            ir = py_clip(ir, lim);
            double vm = rr * ir + er;
            if (vm * dr < 0.0) {
                sr = 0;
                short_r = 1;
                ir = -er / rr;
            } else {
                p_sat = p_sat + vm * ir;
            }
        } else if (!short_r) {
            a = a + dr * dr / rr;
            b = b + dr * er / rr;
        }
        double q = 1.0 + p->battery_r_ohm * a;
        double pp = p->battery_v + p->battery_r_ohm * b;
        double disc = pp * pp - 4.0 * q * p->battery_r_ohm * p_sat;
        vt = (pp + sqrt(disc > 0.0 ? disc : 0.0)) / (2.0 * q);
        free_l = !(sl || short_l);
        free_r = !(sr || short_r);
        if (free_l) il = (dl * vt - el) / rl;
        if (free_r) ir = (dr * vt - er) / rr;
        int new_l = free_l && (il > lim || il < -lim) && dl != 0.0;
        int new_r = free_r && (ir > lim || ir < -lim) && dr != 0.0;
        if (!(new_l || new_r)) break;
        sl = sl || new_l;
        sr = sr || new_r;
    }
    double ib = p_sat / vt + (free_l ? dl * il : 0.0) + (free_r ? dr * ir : 0.0);
    o->il = il; o->ir = ir; o->sl = sl; o->sr = sr; o->vt = vt; o->ib = ib;
}

/* robot.hold (with Drive.effective_duty and Drive.damping) */
static void hold(const Params *p, double duty_l, double duty_r, double h, Held *k) {
    double dl = effective_duty(p, duty_l), dr = effective_duty(p, duty_r);
    double bl = 1.0, br = 1.0;
    if (p->coast) {
        bl = (dl != 0.0) ? 1.0 : 0.0;
        br = (dr != 0.0) ? 1.0 : 0.0;
    }
    double cl = p->torque_per_amp[0] * bl * p->emf[0] / p->resistance_ohm[0],
           cr = p->torque_per_amp[1] * br * p->emf[1] / p->resistance_ohm[1];
    double cbl = p->torque_per_amp_back[0] * bl * p->emf[0] / p->resistance_ohm[0],
           cbr = p->torque_per_amp_back[1] * br * p->emf[1] / p->resistance_ohm[1];
    double im = 1.0 / p->mass_kg, ii = 1.0 / p->inertia;
    double base = im + p->c * p->c * ii;
    double j0 = p->j_side, rr = p->r * p->r;
    double j[2][3] = {{j0 + h * cl, j0, j0 + h * cbl}, {j0 + h * cr, j0, j0 + h * cbr}};
    k->h = h; k->dl = dl; k->dr = dr; k->cl = cl; k->cr = cr; k->cl_back = cbl; k->cr_back = cbr;
    for (int s = 0; s < 2; s++) {
        for (int m = 0; m < 3; m++) {
            k->side[s][m][0] = j[s][m];
            k->side[s][m][1] = 1.0 / j[s][m];
            k->side[s][m][2] = 1.0 / (base + rr / j[s][m]);
        }
    }
    k->bt = h * p->traction_n; k->blb = h * p->lateral_rear_n; k->blf = h * p->lateral_front_n; k->bax = h * p->axle_nm;
    k->w_lb = im + p->a * p->a * ii;
    k->w_lf = im + p->b * p->b * ii;
}

/* robot.substep: the body velocity (v_x, v_y, ω) in its own frame in and out; returns the energy */
static double substep(Core *self, double *pvx, double *pvy, double *pw) {
    const Params *p = &self->p;
    const Held *k = &self->k;
    double h = k->h, dl = k->dl, dr = k->dr;
    double wl = self->wl, wr = self->wr;
    double vx = *pvx, vy = *pvy, w = *pw;
    Currents st;
    if (self->end_valid) st = self->end;
    else currents(p, dl, dr, wl, wr, &st);
    double il = st.il, ir = st.ir;
    int sat_l = st.sl, sat_r = st.sr;
    double p_start = st.vt * st.ib;
    /* back-driven (i * omega < 0: the wheels turn the motor against its current): torque / eta */
    int back_l = il * wl < 0.0 && fabs(wl) > p->back_drive_min_rad_s;
    int back_r = ir * wr < 0.0 && fabs(wr) > p->back_drive_min_rad_s;
    double kl = back_l ? p->torque_per_amp_back[0] : p->torque_per_amp[0];
    double kr = back_r ? p->torque_per_amp_back[1] : p->torque_per_amp[1];
    double cl = back_l ? k->cl_back : k->cl, cr = back_r ? k->cr_back : k->cr;
    int ml = sat_l ? 1 : (back_l ? 2 : 0), mr = sat_r ? 1 : (back_r ? 2 : 0);
    double jl = k->side[0][ml][0], ijl = k->side[0][ml][1], m_tl = k->side[0][ml][2];
    double jr = k->side[1][mr][0], ijr = k->side[1][mr][1], m_tr = k->side[1][mr][2];
    double j0 = p->j_side;
    wl = (j0 * wl + h * (kl * il + (sat_l ? 0.0 : cl * wl))) * ijl;
    wr = (j0 * wr + h * (kr * ir + (sat_r ? 0.0 : cr * wr))) * ijr;
    (void)jl; (void)jr;
    double im = 1.0 / p->mass_kg, ii = 1.0 / p->inertia;
    double c = p->c, a = p->a, b = p->b, r = p->r;
    double bt = k->bt, blb = k->blb, blf = k->blf, bax = k->bax;
    double alpha = p->slip_angle_rad, g_lb, g_lf;
    if (alpha > 0.0) {
        double roll = 0.5 * (fabs(vx - c * w) + fabs(vx + c * w)) * alpha;
        g_lb = roll / blb;
        g_lf = roll / blf;
    } else {
        g_lb = g_lf = 0.0;
    }
    double m_lb = 1.0 / (k->w_lb + g_lb), m_lf = 1.0 / (k->w_lf + g_lf);
    double l0 = self->imp[0], l1 = self->imp[1], l2 = self->imp[2], l3 = self->imp[3], l4 = self->imp[4],
           l5 = self->imp[5];
    vx += im * (l0 + l1);
    vy += im * (l2 + l3);
    w += ii * (c * (l1 - l0) - a * l2 + b * l3);
    wl += ijl * (l4 - r * l0);
    wr += ijr * (l5 - r * l1);
    const double tol2 = p->tol2, SOR = p->sor;
    double cii = c * ii, aii = a * ii, bii = b * ii, rjl = r * ijl, rjr = r * ijr;
    double sjl = SOR * jl, sjr = SOR * jr, stl = SOR * m_tl, str_ = SOR * m_tr, slb = SOR * m_lb, slf = SOR * m_lf;
    for (long it = 0; it < p->iterations; it++) {
        double v0x = vx, v0y = vy, w0 = w, wl0 = wl, wr0 = wr, n, d;
        n = clamp_cond(l4 - sjl * wl, bax); /* axle left */
        d = n - l4;
        wl += ijl * d;
        l4 = n;
        n = clamp_cond(l5 - sjr * wr, bax); /* axle right */
        d = n - l5;
        wr += ijr * d;
        l5 = n;
        n = clamp_cond(l0 - stl * (vx - c * w - r * wl), bt); /* traction left */
        d = n - l0;
        l0 = n;
        vx += im * d;
        w -= cii * d;
        wl -= rjl * d;
        n = clamp_cond(l1 - str_ * (vx + c * w - r * wr), bt); /* traction right */
        d = n - l1;
        l1 = n;
        vx += im * d;
        w += cii * d;
        wr -= rjr * d;
        n = clamp_cond(l2 - slb * (vy - a * w + g_lb * l2), blb); /* lateral rear */
        d = n - l2;
        l2 = n;
        vy += im * d;
        w -= aii * d;
        n = clamp_cond(l3 - slf * (vy + b * w + g_lf * l3), blf); /* lateral front */
        d = n - l3;
        l3 = n;
        vy += im * d;
        w += bii * d;
        double dx = vx - v0x, dy = vy - v0y, dw = w - w0, dl_ = wl - wl0, dr_ = wr - wr0;
        if (dx * dx + dy * dy + dw * dw + dl_ * dl_ + dr_ * dr_ <= tol2) break;
    }
    currents(p, dl, dr, wl, wr, &self->end);
    self->end_valid = 1;
    double energy = 0.5 * h * (p_start + self->end.vt * self->end.ib);
    self->wl = wl; self->wr = wr;
    self->imp[0] = l0; self->imp[1] = l1; self->imp[2] = l2; self->imp[3] = l3; self->imp[4] = l4; self->imp[5] = l5;
    *pvx = vx; *pvy = vy; *pw = w;
    return energy;
}

/* World.step_period's inlined physics step: the world-frame velocity and the angle in, the force
 * and torque that bring the body to the step's end velocity out. */
static double step_world(Core *self, double velx, double vely, double angle, double wz, double *fx, double *fy,
                         double *torque) {
    double ca = cos(angle), sa = sin(angle);
    double vx = ca * velx + sa * vely, vy = -sa * velx + ca * vely;
    double nx = vx, ny = vy, nw = wz;
    double energy = substep(self, &nx, &ny, &nw);
    double d1 = nx - vx, d2 = ny - vy;
    double h = self->k.h;
    double m_over_h = self->p.mass_kg / h, i_over_h = self->p.inertia / h;
    *fx = m_over_h * (ca * d1 - sa * d2);
    *fy = m_over_h * (sa * d1 + ca * d2);
    *torque = i_over_h * (nw - wz);
    return energy;
}

/* ------------------------------------------------------------------------------------------ */

static int check_positive(const char *name, double v) {
    if (!(v > 0.0) || !isfinite(v)) {
        PyObject *f = PyFloat_FromDouble(v);
        if (f != NULL) {
            PyErr_Format(PyExc_ValueError, "Core: %s must be positive and finite, got %R", name, f);
            Py_DECREF(f);
        }
        return -1;
    }
    return 0;
}

/* robot.Params, its motor.Drive and robot.Solver, read by their Python names (_core.h: SfField) */
#define FIELD(kind, name) SF_FIELD(Params, kind, name)
static const SfField PARAMS_FIELDS[] = {
    FIELD('d', mass_kg), FIELD('d', inertia), FIELD('d', r), FIELD('d', c), FIELD('d', a), FIELD('d', b),
    FIELD('d', j_side), FIELD('d', traction_n), FIELD('d', lateral_rear_n), FIELD('d', lateral_front_n),
    FIELD('d', axle_nm), FIELD('d', slip_angle_rad), FIELD('l', iterations)};
static const SfField DRIVE_FIELDS[] = {
    FIELD('d', battery_v), FIELD('d', battery_r_ohm), FIELD('2', torque_per_amp), FIELD('2', torque_per_amp_back),
    FIELD('2', emf), FIELD('2', resistance_ohm), FIELD('d', current_limit_a), FIELD('d', deadband_duty),
    FIELD('p', coast)};
static const SfField SOLVER_FIELDS[] = {FIELD('d', sor), FIELD('d', tol2), FIELD('d', back_drive_min_rad_s)};

int sf_read_fields(PyObject *o, const SfField *fields, size_t n, void *base, const char *what) {
    for (size_t i = 0; i < n; i++) {
        const SfField *f = &fields[i];
        char *dst = (char *)base + f->offset;
        PyObject *v = PyObject_GetAttrString(o, f->name);
        if (v == NULL) {
            if (!PyErr_ExceptionMatches(PyExc_AttributeError)) return -1; /* a property that raised: as it is */
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "%s has no field %s", what, f->name);
            return -1;
        }
        int bad = 0;
        if (f->kind == 'd') {
            *(double *)dst = PyFloat_AsDouble(v);
            bad = PyErr_Occurred() != NULL;
        } else if (f->kind == 'l') {
            *(long *)dst = PyLong_AsLong(v);
            bad = PyErr_Occurred() != NULL;
        } else if (f->kind == 'p') {
            if (PyBool_Check(v)) *(int *)dst = v == Py_True;
            else bad = !PyErr_Format(PyExc_TypeError, "a bool, got %R", v);
        } else { /* a pair of floats: any sequence of two */
            PyObject *seq = PySequence_Fast(v, "a sequence of two floats");
            if (seq == NULL) bad = 1;
            else {
                if (PySequence_Fast_GET_SIZE(seq) != 2) {
                    bad = !PyErr_Format(PyExc_TypeError, "two floats, got %zd values", PySequence_Fast_GET_SIZE(seq));
                } else {
                    for (int k = 0; k < 2 && !bad; k++) {
                        ((double *)dst)[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, k));
                        bad = PyErr_Occurred() != NULL;
                    }
                }
                Py_DECREF(seq);
            }
        }
        Py_DECREF(v);
        if (bad) {
            PyObject *type, *value, *tb;
            PyErr_Fetch(&type, &value, &tb);
            PyErr_Format(PyExc_TypeError, "%s.%s: %S", what, f->name, value ? value : Py_None);
            Py_XDECREF(type); Py_XDECREF(value); Py_XDECREF(tb);
            return -1;
        }
    }
    return 0;
}

static int Core_init(Core *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"params", "solver", NULL};
    Params *p = &self->p;
    PyObject *params, *drive, *solver;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO", kwlist, &params, &solver)) return -1;
    if (sf_read_fields(params, PARAMS_FIELDS, sizeof PARAMS_FIELDS / sizeof *PARAMS_FIELDS, p, "Core: params") ||
        sf_read_fields(solver, SOLVER_FIELDS, sizeof SOLVER_FIELDS / sizeof *SOLVER_FIELDS, p, "Core: solver"))
        return -1;
    drive = PyObject_GetAttrString(params, "drive");
    if (drive == NULL) {
        if (PyErr_ExceptionMatches(PyExc_AttributeError)) {
            PyErr_Clear();
            PyErr_SetString(PyExc_TypeError, "Core: params has no field drive");
        }
        return -1;
    }
    int bad = sf_read_fields(drive, DRIVE_FIELDS, sizeof DRIVE_FIELDS / sizeof *DRIVE_FIELDS, p, "Core: params.drive");
    Py_DECREF(drive);
    if (bad) return -1;
    if (check_positive("mass_kg", p->mass_kg) || check_positive("inertia", p->inertia) ||
        check_positive("j_side", p->j_side) || check_positive("drive.resistance_ohm[0]", p->resistance_ohm[0]) ||
        check_positive("drive.resistance_ohm[1]", p->resistance_ohm[1]))
        return -1;
    if (p->iterations < 1) {
        PyErr_Format(PyExc_ValueError, "Core: iterations must be >= 1, got %ld", p->iterations);
        return -1;
    }
    self->held = 0;
    self->wl = self->wr = 0.0;
    for (int i = 0; i < 6; i++) self->imp[i] = 0.0;
    self->end_valid = 0;
    return 0;
}

static int Core_traverse(Core *self, visitproc visit, void *arg) {
    Py_VISIT(self->body);
    return 0;
}

static int Core_clear(Core *self) {
    Py_CLEAR(self->body);
    self->cp_body = NULL;
    return 0;
}

static void Core_dealloc(Core *self) {
    PyObject_GC_UnTrack(self);
    Core_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Core_hold(Core *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "hold(duty_l, duty_r, h) takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    double dl = PyFloat_AsDouble(args[0]), dr = PyFloat_AsDouble(args[1]), h = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return NULL;
    if (!(h > 0.0) || !isfinite(h)) {
        PyErr_Format(PyExc_ValueError, "hold: h must be positive and finite, got %R", args[2]);
        return NULL;
    }
    hold(&self->p, dl, dr, h, &self->k);
    self->held = 1;
    self->end_valid = 0; /* a new Held: the last step's end currents were for another one */
    Py_RETURN_NONE;
}

static int need_held(Core *self) {
    if (!self->held) {
        PyErr_SetString(PyExc_RuntimeError, "Core: hold(duty_l, duty_r, h) a duty pair before stepping");
        return -1;
    }
    return 0;
}

static PyObject *Core_step(Core *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "step(vx, vy, w) takes 3 arguments, got %zd", nargs);
        return NULL;
    }
    double vx = PyFloat_AsDouble(args[0]), vy = PyFloat_AsDouble(args[1]), w = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred() || need_held(self)) return NULL;
    double e = substep(self, &vx, &vy, &w);
    return Py_BuildValue("dddd", vx, vy, w, e);
}

static PyObject *Core_step_world(Core *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "step_world(vel_x, vel_y, angle, w) takes 4 arguments, got %zd", nargs);
        return NULL;
    }
    double vx = PyFloat_AsDouble(args[0]), vy = PyFloat_AsDouble(args[1]), ang = PyFloat_AsDouble(args[2]),
           w = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred() || need_held(self)) return NULL;
    double fx, fy, tq;
    double e = step_world(self, vx, vy, ang, w, &fx, &fy, &tq);
    return Py_BuildValue("dddd", fx, fy, tq, e);
}

static PyObject *Core_bind(Core *self, PyObject *args) {
    PyObject *body;
    unsigned long long cp, gv, ga, gw, sf, st;
    if (!PyArg_ParseTuple(args, "OKKKKKK", &body, &cp, &gv, &ga, &gw, &sf, &st)) return NULL;
    if (!cp || !gv || !ga || !gw || !sf || !st) {
        PyErr_SetString(PyExc_ValueError, "bind: a null cpBody or Chipmunk accessor address");
        return NULL;
    }
    Py_INCREF(body);
    Py_XSETREF(self->body, body);
    self->cp_body = (void *)(uintptr_t)cp;
    self->get_velocity = (get_vect_fn)(uintptr_t)gv;
    self->get_angle = (get_double_fn)(uintptr_t)ga;
    self->get_angular_velocity = (get_double_fn)(uintptr_t)gw;
    self->set_force = (set_vect_fn)(uintptr_t)sf;
    self->set_torque = (set_double_fn)(uintptr_t)st;
    Py_RETURN_NONE;
}

static PyObject *Core_step_body(Core *self, PyObject *Py_UNUSED(ignored)) {
    if (self->cp_body == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Core: bind() a body before step_body()");
        return NULL;
    }
    if (need_held(self)) return NULL;
    return PyFloat_FromDouble(sf_core_step_body((PyObject *)self));
}

/* For _period.c: the world's substep loop holds and steps the core without a Python frame. */
int sf_core_check_bound(PyObject *o) {
    if (!PyObject_TypeCheck(o, &CoreType)) {
        PyErr_Format(PyExc_TypeError, "run: core must be a sonarfollow.envs._core.Core, got %.80s", Py_TYPE(o)->tp_name);
        return -1;
    }
    if (((Core *)o)->cp_body == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "run: the Core is not bound to a body (Core.bind)");
        return -1;
    }
    return 0;
}

void sf_core_hold(PyObject *o, double duty_l, double duty_r, double h) {
    Core *self = (Core *)o;
    hold(&self->p, duty_l, duty_r, h, &self->k);
    self->held = 1;
    self->end_valid = 0;
}

double sf_core_step_body(PyObject *o) { /* Core_step_body on a bound core that holds a pair */
    Core *self = (Core *)o;
    void *b = self->cp_body;
    Vect v = self->get_velocity(b);
    double ang = self->get_angle(b), w = self->get_angular_velocity(b);
    double fx, fy, tq;
    double e = step_world(self, v.x, v.y, ang, w, &fx, &fy, &tq);
    Vect f = {fx, fy};
    self->set_force(b, f);
    self->set_torque(b, tq);
    return e;
}

static PyObject *Core_get_state(Core *self, PyObject *Py_UNUSED(ignored)) {
    return Py_BuildValue("dd(dddddd)", self->wl, self->wr, self->imp[0], self->imp[1], self->imp[2], self->imp[3],
                         self->imp[4], self->imp[5]);
}

static PyObject *Core_set_state(Core *self, PyObject *args) {
    double wl, wr, i[6];
    if (!PyArg_ParseTuple(args, "dd(dddddd)", &wl, &wr, &i[0], &i[1], &i[2], &i[3], &i[4], &i[5])) return NULL;
    self->wl = wl;
    self->wr = wr;
    for (int k = 0; k < 6; k++) self->imp[k] = i[k];
    self->end_valid = 0;
    Py_RETURN_NONE;
}

static PyMethodDef Core_methods[] = {
    {"hold", (PyCFunction)(void (*)(void))Core_hold, METH_FASTCALL,
     "hold(duty_l, duty_r, h): the duty pair held from now on (robot.hold)"},
    {"step", (PyCFunction)(void (*)(void))Core_step, METH_FASTCALL,
     "step(vx, vy, w) -> (vx, vy, w, energy_j): one physics step in the body frame (robot.substep)"},
    {"step_world", (PyCFunction)(void (*)(void))Core_step_world, METH_FASTCALL,
     "step_world(vel_x, vel_y, angle, w) -> (force_x, force_y, torque, energy_j): the step from the world-frame "
     "velocity"},
    {"bind", (PyCFunction)Core_bind, METH_VARARGS,
     "bind(body, cp_body, get_velocity, get_angle, get_angular_velocity, set_force, set_torque): addresses"},
    {"step_body", (PyCFunction)Core_step_body, METH_NOARGS,
     "step_body() -> energy_j: step_world on the bound body, its force and torque written"},
    {"get_state", (PyCFunction)Core_get_state, METH_NOARGS, "get_state() -> (wl, wr, impulses)"},
    {"set_state", (PyCFunction)Core_set_state, METH_VARARGS, "set_state(wl, wr, impulses)"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "sonarfollow.envs._core.Core",
    .tp_doc = "The follower's physics step compiled (robot.PyCore is the reference)",
    .tp_basicsize = sizeof(Core),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Core_init,
    .tp_dealloc = (destructor)Core_dealloc,
    .tp_traverse = (traverseproc)Core_traverse,
    .tp_clear = (inquiry)Core_clear,
    .tp_methods = Core_methods,
};

static struct PyModuleDef coremodule = {PyModuleDef_HEAD_INIT, "_core",
                                        "The follower's physics step, compiled (see envs/csrc/_core.c).", -1, NULL};

PyMODINIT_FUNC PyInit__core(void) {
    PyObject *m = PyModule_Create(&coremodule);
    if (m == NULL) return NULL;
    if (PyModule_AddType(m, &CoreType) < 0 || sf_sonar_add(m) < 0 || sf_leader_add(m) < 0 || sf_batch_add(m) < 0) {
        Py_DECREF(m);
        return NULL;
    }
#ifndef SF_CORE_SOURCE_SHA256
#define SF_CORE_SOURCE_SHA256 ""
#endif
    /* the sha256 of the sources when it was built (setup.py): envs/core.py refuses a stale build */
    if (PyModule_AddStringConstant(m, "SOURCE_SHA256", SF_CORE_SOURCE_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
