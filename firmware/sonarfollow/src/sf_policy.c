/* The exported policy's layers in order; the model itself is the generated sf_policy_data.h. */
#include "sf_policy.h"

#include "sf_mlp.h"
#include "sf_pgm.h"
#define SF_POLICY_DATA_IMPL
#if __has_include("sf_policy_data.h")
#include "sf_policy_data.h" /* an export on the include path (make POLICY=...) */
#else
#include "generated/sf_policy_data.h" /* the shipped export */
#endif

uint8_t sf_policy_n_in(void) { return SF_POLICY_N_IN; }
uint8_t sf_policy_n_out(void) { return SF_POLICY_N_OUT; }

int8_t sf_policy_run(const int16_t *in, uint8_t n_in, int16_t *out, uint8_t n_out)
{
    if (n_in != SF_POLICY_N_IN || n_out != SF_POLICY_N_OUT) {
        return SF_ERR_SIZE;
    }
    sf_policy_forward(in, out); /* generated: the chain of sf_dense_* calls */
    return SF_OK;
}

int8_t sf_policy_selftest(void)
{
    int16_t in[SF_POLICY_N_IN];
    int16_t out[SF_POLICY_N_OUT];
    for (uint8_t g = 0; g < SF_POLICY_N_GOLDEN; g++) {
        for (uint8_t i = 0; i < SF_POLICY_N_IN; i++) {
            in[i] = SF_READ_I16(&sf_golden_in[(uint16_t)g * SF_POLICY_N_IN + i]);
        }
        sf_policy_forward(in, out);
        for (uint8_t o = 0; o < SF_POLICY_N_OUT; o++) {
            if (out[o] != SF_READ_I16(&sf_golden_out[(uint16_t)g * SF_POLICY_N_OUT + o])) {
                return SF_ERR_SELFTEST;
            }
        }
    }
    return SF_OK;
}
