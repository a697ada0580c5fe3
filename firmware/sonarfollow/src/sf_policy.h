/* The exported policy: inference and its boot self-test against the golden vectors. */
#ifndef SF_POLICY_H
#define SF_POLICY_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { SF_OK = 0, SF_ERR_SIZE = -1, SF_ERR_SELFTEST = -2 };

/* in: n_in int16 features (ticks history newest first, then previous PWM * action gain);
 * out: n_out int16 PWM duties in [-255, 255]. Returns SF_OK or SF_ERR_SIZE. */
int8_t sf_policy_run(const int16_t *in, uint8_t n_in, int16_t *out, uint8_t n_out);

/* Runs every golden vector; SF_OK when all match bit for bit, else SF_ERR_SELFTEST. */
int8_t sf_policy_selftest(void);

uint8_t sf_policy_n_in(void);
uint8_t sf_policy_n_out(void);

#ifdef __cplusplus
}
#endif

#endif /* SF_POLICY_H */
