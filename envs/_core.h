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

#ifdef __cplusplus
}
#endif
#endif
