/* sonarfollow.envs._core.Sonar — the sonar's exact beam geometry compiled: SonarPair.cast_from,
 * face_return, corner_return and Beam.__call__ (envs/sonar.py), transcribed operation for
 * operation so that every echo is the same IEEE double, bit for bit (see _core.c for the rules:
 * same order, no contraction, libm's cos/sin/atan2 as Python's math calls them).
 *
 * math.hypot is CPython's own algorithm (vector_norm in Modules/mathmodule.c: scaled, squared
 * and summed without loss, one differential correction), transcribed below (py_hypot). The
 * shadow test is a pymunk segment query: the Python callable passed to Sonar.cast, or (the
 * compiled period, _period.c) cpSpaceSegmentQueryFirst called through its address. The candidate heap is heapq's algorithm (siftdown/siftup as in
 * CPython's _heapq) on the same tuples' order, so ties pop in the same order too.
 */
#include "_core.h"

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_BEAM_POINTS 32

typedef struct { double rho, px, py; long owner; double weak; } Cand;
typedef struct { double dp; Py_ssize_t order; double f[7]; long owner; } Pending;
typedef struct { double rho, px, py; } Seen;

typedef struct {
    PyObject_HEAD
    double max_r, corner_r, tan_m, beam_max, tol_m; /* beam_max: the widest of both beams (the cull) */
    int iterations;
    int nb, ns;
    double br[MAX_BEAM_POINTS], bth[MAX_BEAM_POINTS], bslope[MAX_BEAM_POINTS];
    double sr[MAX_BEAM_POINTS], sth[MAX_BEAM_POINTS], sslope[MAX_BEAM_POINTS]; /* the small-target beam */
    /* scratch, grown as needed */
    SfFace *faces;
    Py_ssize_t cap_f;
    Cand *cands;
    Py_ssize_t cap_c;
    Pending *pend;
    Py_ssize_t cap_p;
    Seen *seen;
    Py_ssize_t cap_s;
} Sonar;

/* CPython's m_atan2 (mathmodule.c): its special cases, then libm's atan2 */
static double py_atan2(double y, double x) {
    if (isnan(x) || isnan(y)) return NAN;
    if (isinf(y)) {
        if (isinf(x)) {
            if (copysign(1., x) == 1.) return copysign(0.25 * Py_MATH_PI, y);
            return copysign(0.75 * Py_MATH_PI, y);
        }
        return copysign(0.5 * Py_MATH_PI, y);
    }
    if (isinf(x) || y == 0.) {
        if (copysign(1., x) == 1.) return copysign(0., y);
        return copysign(Py_MATH_PI, y);
    }
    return atan2(y, x);
}

double sf_atan2(double y, double x) { return py_atan2(y, x); }

/* CPython's vector_norm for two values (math.hypot): its special cases, the scaling to [0.5, 1),
 * the error-free squares (fma) and sums, the differential correction */
static double hypot_norm2(double x0, double x1, double max) {
    int max_e;
    frexp(max, &max_e);
    if (max_e < -1023) return DBL_MIN * hypot_norm2(x0 / DBL_MIN, x1 / DBL_MIN, max / DBL_MIN);
    double scale = ldexp(1.0, -max_e), csum = 1.0, frac1 = 0.0, frac2 = 0.0, v[2] = {x0, x1}, x, h, hi, lo, sum;
    for (int i = 0; i < 2; i++) {
        x = v[i] * scale;
        hi = x * x; /* dl_mul */
        lo = fma(x, x, -hi);
        sum = csum + hi; /* dl_fast_sum */
        frac2 += hi - (sum - csum);
        csum = sum;
        frac1 += lo;
    }
    h = sqrt(csum - 1.0 + (frac1 + frac2));
    hi = -h * h;
    lo = fma(-h, h, -hi);
    sum = csum + hi;
    frac2 += hi - (sum - csum);
    csum = sum;
    frac1 += lo;
    x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);
    return h / scale;
}

double sf_hypot(double x, double y) {
    double a = fabs(x), b = fabs(y), max = 0.0;
    int found_nan = isnan(a) || isnan(b);
    if (a > max) max = a;
    if (b > max) max = b;
    if (isinf(max)) return max;
    if (found_nan) return NAN;
    if (max == 0.0) return max;
    return hypot_norm2(a, b, max);
}

/* kept as a call that cannot fail (the callers' error paths stay as they were) */
static inline int py_hypot(Sonar *S, double x, double y, double *out) {
    *out = sf_hypot(x, y);
    return 0;
}

/* Beam.__call__ on a table (ranges r, half-widths th, slopes sl of n points) */
static double beam_table(const double *r, const double *th, const double *sl, int n, double rho) {
    if (rho <= r[0]) return th[0];
    if (rho >= r[n - 1]) return th[n - 1];
    int lo = 0, hi = n; /* bisect_right(r, rho) */
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (rho < r[mid]) hi = mid;
        else lo = mid + 1;
    }
    int k = lo - 1;
    return th[k] + sl[k] * (rho - r[k]);
}

static double beam(const Sonar *S, double rho) { return beam_table(S->br, S->bth, S->bslope, S->nb, rho); }
static double small_beam(const Sonar *S, double rho) { return beam_table(S->sr, S->sth, S->sslope, S->ns, rho); }

static inline double py_min(double a, double b) { return (b < a) ? b : a; } /* min(a, b) */
static inline double py_max(double a, double b) { return (b > a) ? b : a; } /* max(a, b) */

/* SonarPair.face_return: 1 and (rho, t, weak) for a return, 0 for none, -1 on error */
static int face_return(Sonar *S, double sx, double sy, double ux, double uy, const double *f, int mirror,
                       double *o_rho, double *o_t, double *o_weak) {
    double x0 = f[0], y0 = f[1], ex = f[2], ey = f[3], length = f[4], nx = f[5], ny = f[6];
    double qx = x0 - sx, qy = y0 - sy;
    double dp = -(nx * qx + ny * qy);
    if (dp <= 0.0) return 0;
    double tf = -(ex * qx + ey * qy);
    double lo = 0.0, hi = length;
    if (mirror) {
        double half = dp * S->tan_m;
        lo = (tf - half > 0.0) ? tf - half : 0.0;
        hi = (tf + half < length) ? tf + half : length;
        if (lo > hi) return 0;
    }
    double t = (tf < lo) ? lo : ((tf > hi) ? hi : tf);
    double rho;
    if (py_hypot(S, dp, t - tf, &rho)) return -1;
    double th = beam(S, rho);
    double cu_q = ux * qy - uy * qx;
    double cu_e = ux * ey - uy * ex;
    double du_q = ux * qx + uy * qy;
    double du_e = ux * ex + uy * ey;
    for (int it = 0; it < S->iterations; it++) {
        double c = cos(th), s = sin(th);
        double a0 = c * cu_q + s * du_q, a1 = c * cu_e + s * du_e;
        double b0 = c * cu_q - s * du_q, b1 = c * cu_e - s * du_e;
        double wlo = lo, whi = hi, x;
        if (a1 > 0.0) {
            x = -a0 / a1;
            if (x > wlo) wlo = x;
        } else if (a1 < 0.0) {
            x = -a0 / a1;
            if (x < whi) whi = x;
        } else if (a0 < 0.0) {
            return 0;
        }
        if (b1 < 0.0) {
            x = -b0 / b1;
            if (x > wlo) wlo = x;
        } else if (b1 > 0.0) {
            x = -b0 / b1;
            if (x < whi) whi = x;
        } else if (b0 > 0.0) {
            return 0;
        }
        if (wlo > whi) return 0;
        double t_new = (tf < wlo) ? wlo : ((tf > whi) ? whi : tf);
        if (py_hypot(S, dp, t_new - tf, &rho)) return -1;
        double th_new = beam(S, rho);
        int converged = fabs(t_new - t) < S->tol_m || th_new >= th;
        t = t_new;
        th = th_new;
        if (converged) break;
    }
    double qtx = qx + ex * t, qty = qy + ey * t;
    double off = fabs(py_atan2(ux * qty - uy * qtx, ux * qtx + uy * qty));
    double weak = (th > 0) ? py_min(1.0, off / th) : 1.0;
    if (mirror && S->tan_m > 0) weak = py_max(weak, py_min(1.0, fabs(t - tf) / (dp * S->tan_m)));
    *o_rho = rho;
    *o_t = t;
    *o_weak = weak;
    return 1;
}

/* SonarPair.corner_return: 1 and (rho, weak), 0 for none, -1 on error */
static int corner_return(Sonar *S, double sx, double sy, double ux, double uy, double px, double py,
                         double *o_rho, double *o_weak) {
    double dx = px - sx, dy = py - sy;
    double rho;
    if (py_hypot(S, dx, dy, &rho)) return -1;
    if (rho > S->corner_r || rho <= 0.0) return 0;
    double off = fabs(py_atan2(ux * dy - uy * dx, ux * dx + uy * dy));
    double th = small_beam(S, rho);
    if (off > th) return 0;
    *o_rho = rho;
    *o_weak = (th > 0) ? off / th : 1.0;
    return 1;
}

/* -- heapq on the candidates, in the order of the tuples (rho, px, py, owner, weak) ---------- */

static inline int cand_lt(const Cand *a, const Cand *b) {
    if (a->rho != b->rho) return a->rho < b->rho;
    if (a->px != b->px) return a->px < b->px;
    if (a->py != b->py) return a->py < b->py;
    if (a->owner != b->owner) return a->owner < b->owner;
    if (a->weak != b->weak) return a->weak < b->weak;
    return 0;
}

static void siftdown(Cand *h, Py_ssize_t startpos, Py_ssize_t pos) {
    Cand newitem = h[pos];
    while (pos > startpos) {
        Py_ssize_t parentpos = (pos - 1) >> 1;
        if (!cand_lt(&newitem, &h[parentpos])) break;
        h[pos] = h[parentpos];
        h[parentpos] = newitem;
        pos = parentpos;
    }
}

static void siftup(Cand *h, Py_ssize_t n, Py_ssize_t pos) {
    Py_ssize_t startpos = pos, limit = n >> 1;
    while (pos < limit) {
        Py_ssize_t childpos = 2 * pos + 1;
        if (childpos + 1 < n && !cand_lt(&h[childpos], &h[childpos + 1])) childpos += 1;
        Cand tmp = h[childpos];
        h[childpos] = h[pos];
        h[pos] = tmp;
        pos = childpos;
    }
    siftdown(h, startpos, pos);
}

static int grow(void **buf, Py_ssize_t *cap, Py_ssize_t need, size_t size) {
    if (need <= *cap) return 0;
    Py_ssize_t cap2 = *cap ? *cap : 16;
    while (cap2 < need) cap2 *= 2;
    void *p = PyMem_Realloc(*buf, (size_t)cap2 * size);
    if (p == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    *buf = p;
    *cap = cap2;
    return 0;
}

static int push_cand(Sonar *S, Py_ssize_t *n, double rho, double px, double py, long owner, double weak, int heap) {
    if (grow((void **)&S->cands, &S->cap_c, *n + 1, sizeof(Cand))) return -1;
    Cand c = {rho, px, py, owner, weak};
    S->cands[*n] = c;
    *n += 1;
    if (heap) siftdown(S->cands, 0, *n - 1);
    return 0;
}

/* a face tuple (x0, y0, ex, ey, length, nx, ny, owner) */
static int read_face(PyObject *face, double *f, long *owner) {
    if (!PyTuple_Check(face) || PyTuple_GET_SIZE(face) != 8) {
        PyErr_Format(PyExc_TypeError, "Sonar.cast: a face must be a tuple (x0, y0, ex, ey, length, nx, ny, owner), "
                     "got %R", face);
        return -1;
    }
    for (int i = 0; i < 7; i++) {
        f[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(face, i));
        if (f[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    *owner = PyLong_AsLong(PyTuple_GET_ITEM(face, 7));
    if (*owner == -1 && PyErr_Occurred()) return -1;
    return 0;
}

typedef struct { double x, y; } SVect; /* cpVect */
typedef struct { uintptr_t group; unsigned int categories, mask; } SFilter; /* cpShapeFilter */
typedef struct { void *shape; SVect point, normal; double alpha; } SQueryInfo; /* cpSegmentQueryInfo */
typedef void *(*query_fn)(void *, SVect, SVect, double, SFilter, SQueryInfo *);

/* SonarPair._shadowed: through the Python callable, or transcribed with cpSpaceSegmentQueryFirst
 * called through its address (pymunk's segment_query_first is not None exactly when the shape
 * it finds is not NULL): 1 shadowed, 0 not, -1 error */
static int shadowed(const SfShadow *sh, double sx, double sy, double px, double py, double rho) {
    if (sh->query != NULL) {
        if (rho <= 0.03) return 0;
        double f = (rho - 0.02) / rho;
        SVect a = {sx, sy}, b = {sx + (px - sx) * f, sy + (py - sy) * f};
        SFilter filter = {sh->group, sh->categories, sh->mask};
        SQueryInfo info;
        return ((query_fn)sh->query)(sh->cp_space, a, b, 0.0, filter, &info) != NULL;
    }
    PyObject *r = PyObject_CallFunction(sh->fn, "Oddddd", sh->space, sx, sy, px, py, rho);
    if (r == NULL) return -1;
    int v = PyObject_IsTrue(r);
    Py_DECREF(r);
    return v;
}

#define LEADER 0L

/* SonarPair.cast_from on faces already read: 0 and *out, or -1 with an exception set */
int sf_sonar_cast(PyObject *sonar, double sx, double sy, double ux, double uy, const SfFace *lf, Py_ssize_t nl,
                  const SfFace *stat, Py_ssize_t nstat, const SfShadow *sh, SfEcho *out) {
    Sonar *S = (Sonar *)sonar;
    const SfFace *groups[2] = {lf, stat};
    Py_ssize_t counts[2] = {nl, nstat};
    double max_r = S->max_r, corner_r = S->corner_r, tan_m = S->tan_m;
    Py_ssize_t nc = 0, np_ = 0, ns = 0;
    double tmax = S->beam_max;
    double cm = cos(tmax), sm = sin(tmax);
    double bmx = ux * cm + uy * sm, bmy = uy * cm - ux * sm;
    double bpx = ux * cm - uy * sm, bpy = uy * cm + ux * sm;
    int wide = tmax < Py_MATH_PI / 2;
    Py_ssize_t n_static = 0;
    for (int g = 0; g < 2; g++) {
        Py_ssize_t n = counts[g];
        if (g == 1) n_static = n;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double *f = groups[g][i].f;
            long owner = groups[g][i].owner;
            double x0 = f[0], y0 = f[1], ex = f[2], ey = f[3], length = f[4], nx = f[5], ny = f[6];
            double dp = nx * (sx - x0) + ny * (sy - y0);
            if (dp <= 0.0) continue;
            if (dp > max_r) continue;
            if (wide) {
                double qx = x0 - sx, qy = y0 - sy;
                double rx = qx + ex * length, ry = qy + ey * length;
                if ((bmx * qy - bmy * qx < 0.0 && bmx * ry - bmy * rx < 0.0) ||
                    (bpx * qy - bpy * qx > 0.0 && bpx * ry - bpy * rx > 0.0))
                    continue;
            }
            if (g == 1) { /* examined lazily, nearest plane first */
                if (grow((void **)&S->pend, &S->cap_p, np_ + 1, sizeof(Pending))) return -1;
                Pending *pe = &S->pend[np_];
                pe->dp = dp;
                pe->order = np_;
                memcpy(pe->f, f, sizeof pe->f);
                pe->owner = owner;
                np_ += 1;
                continue;
            }
            double vr, vt, vw, er = 0.0, et = 0.0, ew = 0.0;
            int echo = 0;
            int k = face_return(S, sx, sy, ux, uy, f, 0, &vr, &vt, &vw);
            if (k < 0) return -1;
            if (k == 0 || vr > max_r) {
                echo = 0;
            } else {
                if (grow((void **)&S->seen, &S->cap_s, ns + 1, sizeof(Seen))) return -1;
                S->seen[ns].rho = vr;
                S->seen[ns].px = x0 + ex * vt;
                S->seen[ns].py = y0 + ey * vt;
                ns += 1;
                double tf = ex * (sx - x0) + ey * (sy - y0);
                if (fabs(vt - tf) <= dp * tan_m) {
                    echo = 1;
                    er = vr; et = vt; ew = vw;
                } else {
                    echo = face_return(S, sx, sy, ux, uy, f, 1, &er, &et, &ew);
                    if (echo < 0) return -1;
                }
            }
            if (echo && er <= max_r) {
                if (push_cand(S, &nc, er, x0 + ex * et, y0 + ey * et, owner, ew, 0)) return -1;
            }
            if (dp <= corner_r) {
                double pts[2][2] = {{x0, y0}, {x0 + ex * length, y0 + ey * length}};
                for (int c = 0; c < 2; c++) {
                    double cr, cw;
                    int kc = corner_return(S, sx, sy, ux, uy, pts[c][0], pts[c][1], &cr, &cw);
                    if (kc < 0) return -1;
                    if (kc) {
                        if (push_cand(S, &nc, cr, pts[c][0], pts[c][1], owner, cw, 0)) return -1;
                    }
                }
            }
        }
    }
    int shadowing = n_static > 0;
    int sees = 0;
    if (shadowing) {
        for (Py_ssize_t i = 0; i < ns; i++) { /* any(not shadowed(...)): in order, stops at the first */
            int v = shadowed(sh, sx, sy, S->seen[i].px, S->seen[i].py, S->seen[i].rho);
            if (v < 0) return -1;
            if (!v) {
                sees = 1;
                break;
            }
        }
    } else {
        sees = ns > 0;
    }
    /* pending.sort(): by plane distance, then order (unique) — a stable insertion sort by dp */
    for (Py_ssize_t i = 1; i < np_; i++) {
        Pending key = S->pend[i];
        Py_ssize_t j = i - 1;
        while (j >= 0 && (key.dp < S->pend[j].dp)) {
            S->pend[j + 1] = S->pend[j];
            j--;
        }
        S->pend[j + 1] = key;
    }
    for (Py_ssize_t i = (nc >> 1) - 1; i >= 0; i--) siftup(S->cands, nc, i); /* heapify */
    Py_ssize_t ip = 0;
    for (;;) {
        double bound = nc ? S->cands[0].rho : Py_HUGE_VAL;
        while (ip < np_ && S->pend[ip].dp < bound) {
            Pending pe = S->pend[ip];
            ip += 1;
            const double *f = pe.f;
            double x0 = f[0], y0 = f[1], ex = f[2], ey = f[3], length = f[4];
            double er, et, ew;
            int k = face_return(S, sx, sy, ux, uy, f, 1, &er, &et, &ew);
            if (k < 0) return -1;
            if (k && er <= max_r) {
                if (push_cand(S, &nc, er, x0 + ex * et, y0 + ey * et, pe.owner, ew, 1)) return -1;
            }
            if (pe.dp <= corner_r) {
                double pts[2][2] = {{x0, y0}, {x0 + ex * length, y0 + ey * length}};
                for (int c = 0; c < 2; c++) {
                    double cr, cw;
                    int kc = corner_return(S, sx, sy, ux, uy, pts[c][0], pts[c][1], &cr, &cw);
                    if (kc < 0) return -1;
                    if (kc) {
                        if (push_cand(S, &nc, cr, pts[c][0], pts[c][1], pe.owner, cw, 1)) return -1;
                    }
                }
            }
            bound = nc ? S->cands[0].rho : Py_HUGE_VAL;
        }
        if (nc == 0) {
            SfEcho none = {Py_HUGE_VAL, 0.0, 0.0, 0, sees, 0, 0.0};
            *out = none;
            return 0;
        }
        /* heappop */
        Cand best;
        Cand last = S->cands[nc - 1];
        nc -= 1;
        if (nc == 0) {
            best = last;
        } else {
            best = S->cands[0];
            S->cands[0] = last;
            siftup(S->cands, nc, 0);
        }
        if (shadowing) {
            int v = shadowed(sh, sx, sy, best.px, best.py, best.rho);
            if (v < 0) return -1;
            if (v) continue;
        }
        int lead = best.owner == LEADER;
        SfEcho e = {best.rho, best.px, best.py, 1, sees || lead, lead, best.weak};
        *out = e;
        return 0;
    }
}

/* Sonar.cast: the face lists read into the scratch array, then sf_sonar_cast */
static PyObject *Sonar_cast(Sonar *S, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError,
                     "cast(sx, sy, ux, uy, leader_faces, static_faces, shadowed, space) takes 8 arguments, got %zd",
                     nargs);
        return NULL;
    }
    double sx = PyFloat_AsDouble(args[0]), sy = PyFloat_AsDouble(args[1]), ux = PyFloat_AsDouble(args[2]),
           uy = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred()) return NULL;
    Py_ssize_t counts[2] = {0, 0};
    for (int g = 0; g < 2; g++) {
        PyObject *seq = PySequence_Fast(args[4 + g], "Sonar.cast: faces must be a sequence of face tuples");
        if (seq == NULL) return NULL;
        Py_ssize_t n = PySequence_Fast_GET_SIZE(seq), base = counts[0];
        PyObject **items = PySequence_Fast_ITEMS(seq);
        if (grow((void **)&S->faces, &S->cap_f, base + n, sizeof(SfFace))) {
            Py_DECREF(seq);
            return NULL;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            if (read_face(items[i], S->faces[base + i].f, &S->faces[base + i].owner)) {
                Py_DECREF(seq);
                return NULL;
            }
        }
        counts[g] = n;
        Py_DECREF(seq);
    }
    SfShadow sh = {args[6], args[7], NULL, NULL, 0, 0, 0};
    SfEcho e;
    if (sf_sonar_cast((PyObject *)S, sx, sy, ux, uy, S->faces, counts[0], S->faces + counts[0], counts[1], &sh, &e))
        return NULL;
    if (!e.has_point)
        return Py_BuildValue("dOOOd", e.range, Py_None, e.sees ? Py_True : Py_False, Py_False, 0.0);
    return Py_BuildValue("d(dd)OOd", e.range, e.px, e.py, e.sees ? Py_True : Py_False,
                         e.from_leader ? Py_True : Py_False, e.weak);
}

/* a beam table's three sequences into r, th, sl; its point count, or -1 with an exception */
static int read_beam(PyObject *pr, PyObject *pth, PyObject *psl, double *r, double *th, double *sl, const char *what) {
    PyObject *seqs[3] = {pr, pth, psl};
    double *dst[3] = {r, th, sl};
    Py_ssize_t n = PySequence_Length(pr);
    if (n < 1 || n > MAX_BEAM_POINTS) {
        if (!PyErr_Occurred())
            PyErr_Format(PyExc_ValueError, "Sonar: the %s table needs 1 to %d points, got %zd", what, MAX_BEAM_POINTS, n);
        return -1;
    }
    for (int k = 0; k < 3; k++) {
        Py_ssize_t want = k == 2 ? n - 1 : n;
        PyObject *seq = PySequence_Fast(seqs[k], "Sonar: beam tables must be sequences of floats");
        if (seq == NULL) return -1;
        if (PySequence_Fast_GET_SIZE(seq) != want) {
            PyErr_Format(PyExc_ValueError, "Sonar: %s table %d has %zd values, expected %zd", what, k,
                         PySequence_Fast_GET_SIZE(seq), want);
            Py_DECREF(seq);
            return -1;
        }
        for (Py_ssize_t i = 0; i < want; i++) {
            dst[k][i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
            if (dst[k][i] == -1.0 && PyErr_Occurred()) {
                Py_DECREF(seq);
                return -1;
            }
        }
        Py_DECREF(seq);
    }
    return (int)n;
}

static int Sonar_init(Sonar *S, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"max_range_m", "corner_range_m", "tan_mirror", "beam_r", "beam_th", "beam_slope",
                             "cull_rad", "iterations", "tol_m", "small_r", "small_th", "small_slope", NULL};
    PyObject *br, *bth, *bsl, *sr, *sth, *ssl;
    double max_r, corner_r, tan_m, cull, tol_m;
    int iterations;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "dddOOOdidOOO", kwlist, &max_r, &corner_r, &tan_m, &br, &bth, &bsl,
                                     &cull, &iterations, &tol_m, &sr, &sth, &ssl))
        return -1;
    if (iterations < 1) {
        PyErr_Format(PyExc_ValueError, "Sonar: iterations must be >= 1, got %d", iterations);
        return -1;
    }
    /* everything read and checked before the object changes: a failed (re-)init leaves it as it was */
    double b[3][MAX_BEAM_POINTS], s[3][MAX_BEAM_POINTS];
    int nb = read_beam(br, bth, bsl, b[0], b[1], b[2], "beam");
    if (nb < 0) return -1;
    int ns = read_beam(sr, sth, ssl, s[0], s[1], s[2], "small-target beam");
    if (ns < 0) return -1;
    memcpy(S->br, b[0], sizeof b[0]);
    memcpy(S->bth, b[1], sizeof b[1]);
    memcpy(S->bslope, b[2], sizeof b[2]);
    memcpy(S->sr, s[0], sizeof s[0]);
    memcpy(S->sth, s[1], sizeof s[1]);
    memcpy(S->sslope, s[2], sizeof s[2]);
    S->max_r = max_r;
    S->corner_r = corner_r;
    S->tan_m = tan_m;
    S->beam_max = cull;
    S->iterations = iterations;
    S->tol_m = tol_m;
    S->nb = nb;
    S->ns = ns;
    return 0;
}

static PyObject *Sonar_beam(Sonar *S, PyObject *arg) {
    double rho = PyFloat_AsDouble(arg);
    if (rho == -1.0 && PyErr_Occurred()) return NULL;
    return PyFloat_FromDouble(beam(S, rho));
}

static PyObject *Sonar_face_return(Sonar *S, PyObject *args) {
    double sx, sy, ux, uy, f[7];
    long owner;
    PyObject *face;
    int mirror;
    if (!PyArg_ParseTuple(args, "ddddOp", &sx, &sy, &ux, &uy, &face, &mirror)) return NULL;
    if (read_face(face, f, &owner)) return NULL;
    double rho, t, weak;
    int k = face_return(S, sx, sy, ux, uy, f, mirror, &rho, &t, &weak);
    if (k < 0) return NULL;
    if (k == 0) Py_RETURN_NONE;
    return Py_BuildValue("ddd", rho, t, weak);
}

static PyObject *Sonar_corner_return(Sonar *S, PyObject *args) {
    double sx, sy, ux, uy, px, py;
    if (!PyArg_ParseTuple(args, "dddddd", &sx, &sy, &ux, &uy, &px, &py)) return NULL;
    double rho, weak;
    int k = corner_return(S, sx, sy, ux, uy, px, py, &rho, &weak);
    if (k < 0) return NULL;
    if (k == 0) Py_RETURN_NONE;
    return Py_BuildValue("dd", rho, weak);
}

static void Sonar_dealloc(Sonar *S) {
    PyMem_Free(S->faces);
    PyMem_Free(S->cands);
    PyMem_Free(S->pend);
    PyMem_Free(S->seen);
    Py_TYPE(S)->tp_free((PyObject *)S);
}

static PyMethodDef Sonar_methods[] = {
    {"cast", (PyCFunction)(void (*)(void))Sonar_cast, METH_FASTCALL,
     "cast(sx, sy, ux, uy, leader_faces, static_faces, shadowed, space) -> (range_m, point, sees_leader, "
     "from_leader, weakness): SonarPair.cast_from"},
    {"beam", (PyCFunction)Sonar_beam, METH_O, "beam(rho) -> half-width [rad] (Beam.__call__)"},
    {"face_return", (PyCFunction)Sonar_face_return, METH_VARARGS,
     "face_return(sx, sy, ux, uy, face, mirror) -> (rho, t, weak) | None"},
    {"corner_return", (PyCFunction)Sonar_corner_return, METH_VARARGS,
     "corner_return(sx, sy, ux, uy, px, py) -> (rho, weak) | None"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject SonarType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "sonarfollow.envs._core.Sonar",
    .tp_doc = "The sonar's beam geometry compiled (sonar.SonarPair.cast_from is the reference)",
    .tp_basicsize = sizeof(Sonar),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Sonar_init,
    .tp_dealloc = (destructor)Sonar_dealloc,
    .tp_methods = Sonar_methods,
};

int sf_sonar_check(PyObject *o) {
    if (!PyObject_TypeCheck(o, &SonarType)) {
        PyErr_Format(PyExc_TypeError, "a sonarfollow.envs._core.Sonar is needed, got %.80s", Py_TYPE(o)->tp_name);
        return -1;
    }
    if (((Sonar *)o)->nb < 1) {
        PyErr_SetString(PyExc_RuntimeError, "the Sonar is not initialised");
        return -1;
    }
    return 0;
}

int sf_sonar_add(PyObject *m) {
    return PyModule_AddType(m, &SonarType); /* readies the type and adds it as "Sonar" */
}
