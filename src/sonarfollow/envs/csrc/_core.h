/* sonarfollow.envs._core: what its two sources share (the module is built from both). */
#ifndef SF_CORE_H
#define SF_CORE_H
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* a face (x0, y0, ex, ey, length, nx, ny) and its owner (sonar.faces_of_box's tuples) */
typedef struct { double f[7]; long owner; } SfFace;
/* sonar.Echo: range (inf for none), point (has_point), sees_leader, from_leader, weakness */
typedef struct { double range, px, py; int has_point, sees, from_leader; double weak; } SfEcho;
/* the shadow test: the Python callable fn(space, sx, sy, px, py, rho), or (query not NULL)
 * cpSpaceSegmentQueryFirst at that address on cp_space with the filter (group, categories, mask) */
typedef struct {
    PyObject *fn, *space;
    void *cp_space, *query;
    uintptr_t group;
    unsigned int categories, mask;
} SfShadow;

/* _sonar.c: math.hypot (CPython's algorithm); SonarPair.cast_from on faces read (0, or -1
 * with an exception set); sf_sonar_check: o is an initialised Sonar (0, else -1 and an exception) */
double sf_hypot(double x, double y);
double sf_atan2(double y, double x); /* math.atan2: CPython's special cases, then libm's */
int sf_sonar_cast(PyObject *sonar, double sx, double sy, double ux, double uy, const SfFace *lf, Py_ssize_t nl,
                  const SfFace *stat, Py_ssize_t nstat, const SfShadow *sh, SfEcho *out);
int sf_sonar_check(PyObject *o);

/* _sonar.c: adds the Sonar type to the module; 0 on success, -1 with an exception set */
int sf_sonar_add(PyObject *module);
/* one control period's results (Leader.period) */
typedef struct {
    long ticks[2];
    double widths[2], energy;
    int echo[2], visible;
} SfPeriod;

/* _period.c: World.step_period on a compiled world: its draws from the bit generator's capsule,
 * the sonar and the substeps; state = (cur_l, cur_r, t, speed, vel_angle (NaN: none), w) in
 * and out; 0, or -1 with an exception set. sf_leader_truth: World.truth as 14 doubles (gap,
 * bearing, follower pose, leader pose, follower body velocity, leader velocity). */
int sf_leader_check(PyObject *o);
int sf_leader_period(PyObject *leader, PyObject *core, PyObject *capsule, double lo, double hi, int jitter,
                     long delay, double new_l, double new_r, double state[6], SfPeriod *out);
int sf_leader_truth(PyObject *leader, double out[14]);
/* Parameters cross from Python by name: a field of a Python object (a NamedTuple, a dataclass)
 * read into the C struct field of the same name. kind: 'd' a float, '2' a pair of floats, 'l'
 * an int, 'p' a bool. sf_read_fields: 0, or -1 with a TypeError naming what.field. */
#include <stddef.h>
typedef struct { const char *name; char kind; size_t offset; } SfField;
#define SF_FIELD(type, kind, name) {#name, kind, offsetof(type, name)}
int sf_read_fields(PyObject *o, const SfField *fields, size_t n, void *base, const char *what);

/* _batch.c: adds step_envs (the batched env's step) */
int sf_batch_add(PyObject *module);

/* _period.c: adds the Leader type (the scripted leader and the world's substep loop) */
int sf_leader_add(PyObject *module);

/* _core.c, for _period.c: check that o is a bound Core (0, else -1 with an exception set);
 * hold a duty pair (Core.hold without its checks); one physics step of the bound body
 * (Core.step_body on a bound core that holds a pair), returning its energy [J] */
int sf_core_check_bound(PyObject *o);
void sf_core_hold(PyObject *o, double duty_l, double duty_r, double h);
double sf_core_step_body(PyObject *o);

#ifdef __cplusplus
}
#endif
#endif
