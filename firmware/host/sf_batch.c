/* Host-only glue: run the policy over a batch (for ctypes and the test binary). */
#include <stdint.h>

#include "sf_policy.h"

int32_t sf_policy_run_batch(const int16_t *in, int16_t *out, uint32_t n, uint8_t n_in, uint8_t n_out)
{
    for (uint32_t k = 0; k < n; k++) {
        int8_t rc = sf_policy_run(in + (uint64_t)k * n_in, n_in, out + (uint64_t)k * n_out, n_out);
        if (rc != SF_OK) {
            return rc;
        }
    }
    return sf_policy_selftest();
}
