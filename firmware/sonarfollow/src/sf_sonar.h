/* HC-SR04 driver for the two modules: trigger, echo timing by pin-change interrupt, timeouts.
 * A reading is the echo width in SF_ECHO_TICK_US ticks (same code as the simulated sonar),
 * SF_NO_ECHO when the echo outlasts SF_MAX_TICKS; the status says whether the module answered. */
#ifndef SF_SONAR_H
#define SF_SONAR_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef enum { SF_SONAR_OK = 0, SF_SONAR_NO_ECHO = 1, SF_SONAR_SILENT = 2 } sf_sonar_status_t;

typedef struct {
    uint16_t ticks; /* SF_NO_ECHO unless status == SF_SONAR_OK */
    sf_sonar_status_t status;
} sf_reading_t;

void sf_sonar_init(void);
/* Fire module 0 (left) or 1 (right) and wait (CPU asleep) for its echo or a timeout. */
sf_reading_t sf_sonar_measure(uint8_t module);

#ifdef __cplusplus
}
#endif

#endif /* SF_SONAR_H */
