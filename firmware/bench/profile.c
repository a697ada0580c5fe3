/* Per-layer profile of the int8 kernel on the ATmega328P in simavr: runs each layer of a
 * three-layer exported policy (sf_policy_data.h on the include path; int16 -> uint8 -> uint8 ->
 * int16) over the inputs of sf_bench_inputs.h with interrupts off, timing each sf_dense_* call
 * with Timer1 at clk/1, and prints through the UART:
 *   "P <cycles layer 0> <cycles layer 1> <cycles layer 2> <out0> <out1>"   per input
 *   "D"                                                                    at the end
 * Built and run by export/avrbench.py (python -m sonarfollow.export.avrbench --profile). */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>

#include "sf_bench_inputs.h"
#include "sf_bench_io.h"
#include "sf_mlp.h"
#include "sf_pgm.h"
#define SF_POLICY_DATA_IMPL
#include "sf_policy_data.h"

_Static_assert(SF_POLICY_N_LAYERS == 3, "the profile times three-layer policies");

int main(void)
{
    bench_io_init();
    static int16_t in[SF_BENCH_N_IN];
    static int16_t out[SF_BENCH_N_OUT];
    static uint8_t a[SF_POLICY_MAX_HIDDEN], b[SF_POLICY_MAX_HIDDEN];
    TCNT1 = 0;
    uint16_t t0 = TCNT1;
    const uint16_t overhead = (uint16_t)(TCNT1 - t0);
    uint16_t t[3];
    for (uint16_t k = 0; k < SF_BENCH_N; k++) {
        for (uint8_t i = 0; i < SF_BENCH_N_IN; i++) {
            in[i] = SF_READ_I16(&sf_bench_in[k * SF_BENCH_N_IN + i]);
        }
        TCNT1 = 0;
        t0 = TCNT1;
#if SF_POLICY_ACC24
        sf_dense24_i16_u8(&sf_layers[0], in, a);
#else
        sf_dense_i16_u8(&sf_layers[0], in, a);
#endif
        t[0] = (uint16_t)(TCNT1 - t0 - overhead);
        TCNT1 = 0;
        t0 = TCNT1;
        sf_dense_u8_u8(&sf_layers[1], a, b);
        t[1] = (uint16_t)(TCNT1 - t0 - overhead);
        TCNT1 = 0;
        t0 = TCNT1;
        sf_dense_u8_i16(&sf_layers[2], b, out);
        t[2] = (uint16_t)(TCNT1 - t0 - overhead);
        put('P');
        for (uint8_t j = 0; j < 3; j++) {
            put_int(t[j]);
        }
        for (uint8_t o = 0; o < SF_BENCH_N_OUT; o++) {
            put_int(out[o]);
        }
        put('\n');
    }
    bench_io_done();
    return 0;
}
