/* sonarfollow.envs._core: what its two sources share (the module is built from both). */
#ifndef SF_CORE_H
#define SF_CORE_H
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#ifdef __cplusplus
extern "C" {
#endif

/* _sonar.c: adds the Sonar type to the module; 0 on success, -1 with an exception set */
int sf_sonar_add(PyObject *module);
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
