/* Motor output: Timer2 phase-correct PWM (pins 3 and 11) and one direction pin per side. */
#ifndef SF_MOTOR_H
#define SF_MOTOR_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

void sf_motor_init(void);                     /* both sides off */
void sf_motor_set(int16_t left, int16_t right); /* PWM duty units, clamped to [-255, 255] */

#ifdef __cplusplus
}
#endif

#endif /* SF_MOTOR_H */
