/* sonarfollow.envs._core.step_envs — the batched env's step compiled: for each env of the batch,
 * SonarFollowEnv.step_clipped (envs/sonar_follow.py) on a compiled world, in one call: the
 * period (sf_leader_period: World.step_period's compiled path), the readings pushed into the
 * env's InputState (contract/features.py: InputState.push), the previous duty, the ground truth
 * (World.truth), the named reward terms (SonarFollowEnv._rewards, _search_score), their sum,
 * the episode's end and the info dict (SonarFollowEnv._info), the observation written into the
 * batch's (N, n) float32 array (InputState.observation's plan).
 *
 * The state stays in the Python objects (World, SkidSteer, InputState, the env): read from and
 * written to their instance dicts, so that the single env's Python step, pickling and the
 * firmware harness see what they always saw. An env whose world is not compiled, or whose
 * pymunk space has work only Space.step does, or that renders, is stepped by its own
 * _step_reference (the Python step).
 *
 * Bit-exact with the Python by the rules of _core.c; Python's sum() of the terms is CPython
 * 3.11's (a plain left-to-right float sum from 0: envs/batch.py uses this before 3.12 only).
 */
#include "_core.h"

#include <math.h>
#include <string.h>

enum {
    K_WORLD, K_STEPS, K_INPUTS, K_PREV_ACTION, K_MAX_STEPS, K_LOOP, K_ROBOT, K_CORE, K_SPACE, K_CAPSULE, K_DELAY_RANGE,
    K_DELAY_SUBSTEPS, K_DUTY, K_T, K_LEADER_SPEED, K_VEL_ANGLE, K_LEADER_W, K_CONTACTS, K_TOUCHED, K_HELD_KEY, K_H,
    K_HIST, K_SINCE, K_LAST, K_PREV, K_PRIMED, K_SCENARIO, K_NAME, K_BODIES_TO_CHECK, K_ADD_LATER, K_REMOVE_LATER,
    K_POST_STEP, K_STEP_CLIPPED, K_RENDER_MODE,
    /* info */
    K_REWARDS, K_GAP_M, K_BEARING_RAD, K_COLLISION, K_LEADER_VISIBLE, K_LEADER_ECHO, K_LEADER_IN_BEAM, K_TICKS,
    K_ECHO_US, K_ENERGY_J, K_FOLLOWER_POSE, K_LEADER_POSE, K_LEADER_VELOCITY, K_FOLLOWER_VELOCITY, K_T_S,
    /* reward terms, in REWARD_TERMS order */
    K_R_GAP, K_R_IN_BAND, K_R_BEARING, K_R_COLLISION, K_R_LOST, K_R_EFFORT, K_R_SEARCH,
    K_COUNT
};
static const char *const KEY_NAMES[K_COUNT] = {
    "world", "steps", "inputs", "prev_action", "max_steps", "_loop", "robot", "core", "space", "_capsule",
    "_delay_range", "delay_substeps", "duty", "t", "leader_speed", "_leader_vel_angle", "_leader_w", "contacts",
    "_touched", "_held_key", "h", "hist", "since", "last", "prev", "primed", "scenario", "name", "_bodies_to_check",
    "_add_later", "_remove_later", "_post_step_callbacks", "_step_reference", "render_mode",
    "rewards", "gap_m", "bearing_rad", "collision", "leader_visible", "leader_echo", "leader_in_beam", "ticks",
    "echo_us", "energy_j", "follower_pose", "leader_pose", "leader_velocity", "follower_velocity", "t_s",
    "gap", "in_band", "bearing", "collision", "lost", "effort", "search"};
static PyObject *KEYS[K_COUNT];

/* the batch's constants (one configuration for all its envs) */
typedef struct {
    double w[7], d_safe, band, gap_scale, half_cone, search_v, search_w;
    long max_ticks, history, memory;
    Py_ssize_t n_plan, n_terms;
    double plan_div[64];
    int plan_first[64], plan_count[64];     /* feature j sums terms plan_first[j] .. + plan_count[j] */
    int term_src[256], term_idx[256];
    double term_coef[256];
} Consts;

/* d[key], borrowed; NULL with a KeyError naming it (what AttributeError the Python would raise) */
static PyObject *dget(PyObject *d, int key) {
    PyObject *v = PyDict_GetItemWithError(d, KEYS[key]);
    if (v == NULL && !PyErr_Occurred())
        PyErr_Format(PyExc_AttributeError, "step_envs: no attribute %s", KEY_NAMES[key]);
    return v;
}

static int dset(PyObject *d, int key, PyObject *v) { /* steals v */
    if (v == NULL) return -1;
    int r = PyDict_SetItem(d, KEYS[key], v);
    Py_DECREF(v);
    return r;
}

static int dget_double(PyObject *d, int key, double *out) {
    PyObject *v = dget(d, key);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static PyObject *dict_of(PyObject *o) { /* the instance dict, new reference */
    return PyObject_GenericGetDict(o, NULL);
}

static PyObject *tuple3(const double *v) { return Py_BuildValue("(ddd)", v[0], v[1], v[2]); }

/* World._space_busy: 1 busy, 0 not, -1 error */
static int space_busy(PyObject *space) {
    PyObject *sd = dict_of(space);
    if (sd == NULL) return -1;
    int busy = 0;
    int keys[4] = {K_BODIES_TO_CHECK, K_ADD_LATER, K_REMOVE_LATER, K_POST_STEP};
    for (int k = 0; k < 4 && !busy; k++) {
        PyObject *v = dget(sd, keys[k]);
        if (v == NULL) { Py_DECREF(sd); return -1; }
        busy = PyObject_IsTrue(v);
        if (busy < 0) { Py_DECREF(sd); return -1; }
    }
    Py_DECREF(sd);
    return busy;
}

/* InputState.push(ticks) on its dict */
static int push_inputs(PyObject *idict, const Consts *c, const long ticks[2]) {
    long mt = c->max_ticks;
    long pair[2];
    for (int s = 0; s < 2; s++) pair[s] = (0 < ticks[s] && ticks[s] <= mt) ? ticks[s] : mt;
    PyObject *primed = dget(idict, K_PRIMED);
    if (primed == NULL) return -1;
    int was = PyObject_IsTrue(primed);
    if (was < 0) return -1;
    Py_ssize_t n = 2 * c->history;
    PyObject *hist = PyList_New(n);
    if (hist == NULL) return -1;
    PyObject *old = was ? dget(idict, K_HIST) : NULL;
    if (was && (old == NULL || !PyList_Check(old) || PyList_GET_SIZE(old) != n)) {
        Py_DECREF(hist);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "step_envs: InputState.hist is not a list of 2 * history");
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *v;
        if (!was || i < 2) v = PyLong_FromLong(pair[i % 2]); /* pair * history, or pair + hist[:-2] */
        else v = Py_NewRef(PyList_GET_ITEM(old, i - 2));
        if (v == NULL) { Py_DECREF(hist); return -1; }
        PyList_SET_ITEM(hist, i, v);
    }
    if (dset(idict, K_HIST, hist)) return -1;
    if (!was && dset(idict, K_PRIMED, Py_NewRef(Py_True))) return -1;
    PyObject *since = dget(idict, K_SINCE), *last = dget(idict, K_LAST);
    if (since == NULL || last == NULL) return -1;
    for (int s = 0; s < 2; s++) {
        if (0 < ticks[s] && ticks[s] <= mt) {
            if (PyList_SetItem(since, s, PyLong_FromLong(0)) || PyList_SetItem(last, s, PyLong_FromLong(ticks[s])))
                return -1;
        } else {
            long v = PyLong_AsLong(PyList_GetItem(since, s));
            if (v == -1 && PyErr_Occurred()) return -1;
            v += 1;
            if (c->memory < v) v = c->memory; /* min(since + 1, memory_periods) */
            if (PyList_SetItem(since, s, PyLong_FromLong(v))) return -1;
        }
    }
    return 0;
}

/* InputState.observation's plan, written into a float32 row: per feature the sum of its terms
 * (coef * source[index], left to right from the first: a previous duty of -0.0 stays -0.0) / its
 * divisor (features._terms_sum) */
static int write_obs(PyObject *idict, const Consts *c, float *row) {
    PyObject *src[4] = {dget(idict, K_HIST), dget(idict, K_PREV), dget(idict, K_SINCE), dget(idict, K_LAST)};
    for (int k = 0; k < 4; k++)
        if (src[k] == NULL) return -1;
    for (Py_ssize_t j = 0; j < c->n_plan; j++) {
        double acc = 0.0;
        for (int q = c->plan_first[j]; q < c->plan_first[j] + c->plan_count[j]; q++) {
            PyObject *item = PySequence_GetItem(src[c->term_src[q]], c->term_idx[q]);
            if (item == NULL) return -1;
            double x = PyFloat_AsDouble(item); /* int -> float is exact here (ticks, counts) */
            Py_DECREF(item);
            if (x == -1.0 && PyErr_Occurred()) return -1;
            acc = q == c->plan_first[j] ? c->term_coef[q] * x : acc + c->term_coef[q] * x;
        }
        row[j] = (float)(acc / c->plan_div[j]);
    }
    return 0;
}

static inline double py_min1(double a) { return 1.0 < a ? 1.0 : a; }    /* min(a, 1.0) */
static inline double py_max0(double x) { return x > 0.0 ? x : 0.0; }    /* max(0.0, x) */

/* one env's step_clipped on its compiled world: (reward, terminated, truncated, info), the obs
 * row written; NULL with an exception set */
static PyObject *step_one(PyObject *env, PyObject *ed, PyObject *wd, const Consts *c, double dl, double dr,
                          float *row) {
    PyObject *loop = dget(wd, K_LOOP), *robot = dget(wd, K_ROBOT), *cap = dget(wd, K_CAPSULE);
    PyObject *drange = dget(wd, K_DELAY_RANGE), *duty = dget(wd, K_DUTY), *va_o = dget(wd, K_VEL_ANGLE);
    if (!loop || !robot || !cap || !drange || !duty || !va_o) return NULL;
    PyObject *rd = dict_of(robot);
    if (rd == NULL) return NULL;
    PyObject *core = dget(rd, K_CORE);
    if (core == NULL) { Py_DECREF(rd); return NULL; }
    double lo = 0.0, hi = 0.0, h, state[6];
    int jitter = drange != Py_None;
    if (jitter && !PyArg_ParseTuple(drange, "dd", &lo, &hi)) { Py_DECREF(rd); return NULL; }
    PyObject *dsub = dget(wd, K_DELAY_SUBSTEPS), *contacts = dget(wd, K_CONTACTS);
    if (!dsub || !contacts || !PyArg_ParseTuple(duty, "dd", &state[0], &state[1]) || dget_double(wd, K_H, &h) ||
        dget_double(wd, K_T, &state[2]) || dget_double(wd, K_LEADER_SPEED, &state[3]) ||
        dget_double(wd, K_LEADER_W, &state[5])) {
        Py_DECREF(rd);
        return NULL;
    }
    state[4] = va_o == Py_None ? NAN : PyFloat_AsDouble(va_o);
    long delay = PyLong_AsLong(dsub), n_contacts = PyLong_AsLong(contacts);
    if (PyErr_Occurred()) { Py_DECREF(rd); return NULL; }
    /* World.step_period's compiled path */
    if (dset(wd, K_TOUCHED, PyBool_FromLong(n_contacts > 0))) { Py_DECREF(rd); return NULL; }
    SfPeriod o;
    if (sf_leader_period(loop, core, cap, lo, hi, jitter, delay, dl, dr, state, &o)) { Py_DECREF(rd); return NULL; }
    int collided;
    {
        PyObject *touched = dget(wd, K_TOUCHED), *cn = dget(wd, K_CONTACTS);
        if (!touched || !cn) { Py_DECREF(rd); return NULL; }
        int tv = PyObject_IsTrue(touched);
        long cv = PyLong_AsLong(cn);
        if (tv < 0 || (cv == -1 && PyErr_Occurred())) { Py_DECREF(rd); return NULL; }
        collided = tv || cv > 0;
    }
    if (dset(wd, K_T, PyFloat_FromDouble(state[2])) || dset(wd, K_LEADER_SPEED, PyFloat_FromDouble(state[3])) ||
        dset(wd, K_VEL_ANGLE, isnan(state[4]) ? Py_NewRef(Py_None) : PyFloat_FromDouble(state[4])) ||
        dset(wd, K_LEADER_W, PyFloat_FromDouble(state[5])) ||
        dset(wd, K_DUTY, Py_BuildValue("(dd)", state[0], state[1])) ||
        dset(rd, K_HELD_KEY, Py_BuildValue("(ddd)", state[0], state[1], h))) { /* SkidSteer.held_as */
        Py_DECREF(rd);
        return NULL;
    }
    Py_DECREF(rd);
    /* SonarFollowEnv.step_clipped */
    PyObject *steps_o = dget(ed, K_STEPS), *max_o = dget(ed, K_MAX_STEPS), *inputs = dget(ed, K_INPUTS);
    PyObject *prev_o = dget(ed, K_PREV_ACTION);
    if (!steps_o || !max_o || !inputs || !prev_o) return NULL;
    long steps = PyLong_AsLong(steps_o) + 1, max_steps = PyLong_AsLong(max_o);
    double p0, p1;
    if (PyErr_Occurred() || !PyArg_ParseTuple(prev_o, "dd", &p0, &p1)) return NULL;
    if (dset(ed, K_STEPS, PyLong_FromLong(steps))) return NULL;
    PyObject *idict = dict_of(inputs);
    if (idict == NULL) return NULL;
    if (push_inputs(idict, c, o.ticks)) { Py_DECREF(idict); return NULL; }
    double effort = 0.5 * (fabs(dl - p0) + fabs(dr - p1));
    if (dset(ed, K_PREV_ACTION, Py_BuildValue("(dd)", dl, dr)) || dset(idict, K_PREV, Py_BuildValue("(dd)", dl, dr))) {
        Py_DECREF(idict);
        return NULL;
    }
    if (write_obs(idict, c, row)) { Py_DECREF(idict); return NULL; }
    Py_DECREF(idict);
    double tr[14];
    if (sf_leader_truth(loop, tr)) return NULL;
    double gap = tr[0], bearing = tr[1];
    /* SonarFollowEnv._rewards */
    const double *w = c->w;
    double err = fabs(gap - c->d_safe);
    int vis = o.echo[0] || o.echo[1];
    double ab = fabs(bearing);
    double r[7];
    r[0] = w[0] * (vis ? 1.0 - py_min1(err / c->gap_scale) : 0.0);
    r[1] = w[1] * ((vis && err <= c->band) ? 1.0 : 0.0);
    r[2] = -w[2] * (vis ? py_min1(ab / c->half_cone) : 1.0);
    r[3] = -w[3] * (collided ? 1.0 : 0.0);
    r[4] = -w[4] * (vis ? 0.0 : 1.0);
    r[5] = -w[5] * effort;
    if (vis) {
        r[6] = 0.0;
    } else { /* _search_score(body velocity) */
        double vx = tr[8], wz = tr[10];
        double speed = py_max0(1.0 - fabs(vx / c->search_v - 1.0));
        r[6] = w[6] * (speed * py_max0(1.0 - fabs(wz) / c->search_w));
    }
    double total = 0.0; /* float(sum(rewards.values())): CPython 3.11's sum from 0 */
    for (int k = 0; k < 7; k++) total += r[k];
    PyObject *rewards = PyDict_New();
    if (rewards == NULL) return NULL;
    for (int k = 0; k < 7; k++)
        if (dset(rewards, K_R_GAP + k, PyFloat_FromDouble(r[k]))) { Py_DECREF(rewards); return NULL; }
    /* SonarFollowEnv._info */
    PyObject *scen = dget(wd, K_SCENARIO);
    PyObject *name = scen ? PyObject_GetAttr(scen, KEYS[K_NAME]) : NULL;
    PyObject *info = name ? PyDict_New() : NULL;
    if (info == NULL) { Py_DECREF(rewards); Py_XDECREF(name); return NULL; }
    if (dset(info, K_REWARDS, rewards) || dset(info, K_GAP_M, PyFloat_FromDouble(gap)) ||
        dset(info, K_BEARING_RAD, PyFloat_FromDouble(bearing)) || dset(info, K_COLLISION, PyBool_FromLong(collided)) ||
        dset(info, K_LEADER_VISIBLE, PyBool_FromLong(vis)) ||
        dset(info, K_LEADER_ECHO, Py_BuildValue("(NN)", PyBool_FromLong(o.echo[0]), PyBool_FromLong(o.echo[1]))) ||
        dset(info, K_LEADER_IN_BEAM, PyBool_FromLong(o.visible)) ||
        dset(info, K_TICKS, Py_BuildValue("(ll)", o.ticks[0], o.ticks[1])) ||
        dset(info, K_ECHO_US, Py_BuildValue("(dd)", o.widths[0], o.widths[1])) ||
        dset(info, K_ENERGY_J, PyFloat_FromDouble(o.energy)) || dset(info, K_FOLLOWER_POSE, tuple3(tr + 2)) ||
        dset(info, K_LEADER_POSE, tuple3(tr + 5)) || dset(info, K_LEADER_VELOCITY, tuple3(tr + 11)) ||
        dset(info, K_FOLLOWER_VELOCITY, tuple3(tr + 8)) || dset(info, K_SCENARIO, name) ||
        dset(info, K_T_S, PyFloat_FromDouble(state[2]))) {
        Py_DECREF(info);
        return NULL;
    }
    return Py_BuildValue("(dNNN)", total, PyBool_FromLong(collided), PyBool_FromLong(steps >= max_steps), info);
}

/* the fallback: env._step_reference(dl, dr) (step_clipped in Python), its observation copied into the row */
static PyObject *step_python(PyObject *env, double dl, double dr, float *row, Py_ssize_t n_obs) {
    PyObject *r = PyObject_CallMethod(env, "_step_reference", "dd", dl, dr);
    if (r == NULL) return NULL;
    PyObject *obs = PyTuple_Check(r) && PyTuple_GET_SIZE(r) == 5 ? PyTuple_GET_ITEM(r, 0) : NULL;
    Py_buffer b;
    if (obs == NULL || PyObject_GetBuffer(obs, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "step_envs: step_clipped must return a 5-tuple");
        Py_DECREF(r);
        return NULL;
    }
    if (b.len != (Py_ssize_t)(n_obs * sizeof(float)) || b.format == NULL || strcmp(b.format, "f") != 0) {
        PyErr_Format(PyExc_ValueError, "step_envs: an observation of %zd float32 was expected", n_obs);
        PyBuffer_Release(&b);
        Py_DECREF(r);
        return NULL;
    }
    memcpy(row, b.buf, (size_t)b.len);
    PyBuffer_Release(&b);
    PyObject *out = PyTuple_Pack(4, PyTuple_GET_ITEM(r, 1), PyTuple_GET_ITEM(r, 2), PyTuple_GET_ITEM(r, 3),
                                 PyTuple_GET_ITEM(r, 4));
    Py_DECREF(r);
    return out;
}

static int read_consts(PyObject *t, Consts *c) {
    PyObject *plan;
    if (!PyArg_ParseTuple(t, "(ddddddd)ddddddlllO", &c->w[0], &c->w[1], &c->w[2], &c->w[3], &c->w[4], &c->w[5],
                          &c->w[6], &c->d_safe, &c->band, &c->gap_scale, &c->half_cone, &c->search_v, &c->search_w,
                          &c->max_ticks, &c->history, &c->memory, &plan))
        return -1;
    PyObject *seq = PySequence_Fast(plan, "step_envs: the plan must be a sequence of (divisor, terms)");
    if (seq == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n < 1 || n > 64) {
        PyErr_Format(PyExc_ValueError, "step_envs: the plan has %zd features (1 to 64)", n);
        Py_DECREF(seq);
        return -1;
    }
    int q = 0;
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *terms;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, j), "dO", &c->plan_div[j], &terms)) {
            Py_DECREF(seq);
            return -1;
        }
        PyObject *ts = PySequence_Fast(terms, "step_envs: a plan entry's terms must be (source, index, coef)s");
        if (ts == NULL) { Py_DECREF(seq); return -1; }
        Py_ssize_t m = PySequence_Fast_GET_SIZE(ts);
        c->plan_first[j] = q;
        c->plan_count[j] = (int)m;
        for (Py_ssize_t k = 0; k < m; k++, q++) {
            if (q >= 256 || !PyArg_ParseTuple(PySequence_Fast_GET_ITEM(ts, k), "iid", &c->term_src[q], &c->term_idx[q],
                                              &c->term_coef[q]) || c->term_src[q] < 0 || c->term_src[q] > 3) {
                if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "step_envs: plan entry %zd has a bad term", j);
                Py_DECREF(ts);
                Py_DECREF(seq);
                return -1;
            }
        }
        Py_DECREF(ts);
    }
    c->n_terms = q;
    c->n_plan = n;
    Py_DECREF(seq);
    return 0;
}

/* step_envs(envs, actions, mask, obs, consts) -> list: per env (reward, terminated, truncated,
 * info) if mask[i], else None; obs (N, n) float32 C-contiguous gets each stepped env's row */
static PyObject *step_envs(PyObject *m, PyObject *args) {
    PyObject *envs, *actions, *mask, *obs, *consts;
    if (!PyArg_ParseTuple(args, "O!O!O!OO", &PyList_Type, &envs, &PyList_Type, &actions, &PyList_Type, &mask, &obs,
                          &consts))
        return NULL;
    Py_ssize_t n = PyList_GET_SIZE(envs);
    if (PyList_GET_SIZE(actions) != n || PyList_GET_SIZE(mask) != n) {
        PyErr_Format(PyExc_ValueError, "step_envs: %zd envs but %zd actions and %zd mask entries", n,
                     PyList_GET_SIZE(actions), PyList_GET_SIZE(mask));
        return NULL;
    }
    Consts c;
    if (read_consts(consts, &c)) return NULL;
    Py_buffer b;
    if (PyObject_GetBuffer(obs, &b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) return NULL;
    if (b.format == NULL || strcmp(b.format, "f") != 0 || b.len != (Py_ssize_t)(n * c.n_plan * sizeof(float))) {
        PyErr_Format(PyExc_ValueError, "step_envs: obs must be a C-contiguous float32 array of (%zd, %zd)", n, c.n_plan);
        PyBuffer_Release(&b);
        return NULL;
    }
    PyObject *out = PyList_New(n);
    if (out == NULL) { PyBuffer_Release(&b); return NULL; }
    for (Py_ssize_t i = 0; i < n; i++) {
        int go = PyObject_IsTrue(PyList_GET_ITEM(mask, i));
        if (go < 0) goto fail;
        if (!go) {
            PyList_SET_ITEM(out, i, Py_NewRef(Py_None));
            continue;
        }
        double dl, dr;
        PyObject *a = PyList_GET_ITEM(actions, i);
        if (!PyList_Check(a) || PyList_GET_SIZE(a) != 2) {
            PyErr_Format(PyExc_TypeError, "step_envs: action %zd must be a list [left, right]", i);
            goto fail;
        }
        dl = PyFloat_AsDouble(PyList_GET_ITEM(a, 0));
        dr = PyFloat_AsDouble(PyList_GET_ITEM(a, 1));
        if (PyErr_Occurred()) goto fail;
        PyObject *env = PyList_GET_ITEM(envs, i), *ed = dict_of(env);
        if (ed == NULL) goto fail;
        PyObject *world = dget(ed, K_WORLD), *wd = NULL, *r = NULL;
        float *row = (float *)b.buf + i * c.n_plan;
        int fast = -1; /* 1 compiled, 0 the env's own step_clipped (no world yet: it raises as the single env does) */
        if (world == Py_None) {
            fast = 0;
        } else if (world != NULL && (wd = dict_of(world)) != NULL) {
            PyObject *loop = dget(wd, K_LOOP), *space = dget(wd, K_SPACE), *rm = dget(ed, K_RENDER_MODE);
            if (loop && space && rm) {
                int busy = loop == Py_None ? 1 : space_busy(space);
                if (busy >= 0) fast = busy == 0 && rm == Py_None && sf_leader_check(loop) == 0;
                if (busy == 0 && fast == 0 && PyErr_Occurred()) fast = -1;
            }
        }
        if (fast > 0) r = step_one(env, ed, wd, &c, dl, dr, row);
        else if (fast == 0) r = step_python(env, dl, dr, row, c.n_plan);
        Py_XDECREF(wd);
        Py_DECREF(ed);
        if (r == NULL) goto fail;
        PyList_SET_ITEM(out, i, r);
    }
    PyBuffer_Release(&b);
    return out;
fail:
    PyBuffer_Release(&b);
    Py_DECREF(out);
    return NULL;
}

static PyMethodDef batch_functions[] = {
    {"step_envs", step_envs, METH_VARARGS,
     "step_envs(envs, actions, mask, obs, consts) -> [(reward, terminated, truncated, info) | None]: "
     "SonarFollowEnv.step_clipped of each env with mask[i], its observation written into obs[i]"},
    {NULL, NULL, 0, NULL}};

int sf_batch_add(PyObject *m) {
    for (int k = 0; k < K_COUNT; k++) {
        if (KEYS[k] == NULL && (KEYS[k] = PyUnicode_InternFromString(KEY_NAMES[k])) == NULL) return -1;
    }
    return PyModule_AddFunctions(m, batch_functions);
}
