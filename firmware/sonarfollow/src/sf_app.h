/* The control loop: one call of sf_app_period() per control period. */
#ifndef SF_APP_H
#define SF_APP_H

#ifdef __cplusplus
extern "C" {
#endif

void sf_app_setup(void);
void sf_app_period(void);

#ifdef __cplusplus
}
#endif

#endif /* SF_APP_H */
