/* Kernel bench for the ATmega328P in simavr: runs the exported policy (sf_policy_data.h on the
 * include path) over the inputs of sf_bench_inputs.h with interrupts off (no ISR runs in this
 * build at all), timing each inference with Timer1 at clk/1, and prints through the UART:
 *   "S <selftest rc> <timer overhead cycles>"   once
 *   "O <cycles> <out0> <out1> ..."              per input (cycles net of the timer overhead)
 *   "D"                                          at the end
 * Built and run by export/avrbench.py (python -m sonarfollow.export.avrbench). */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>

#include "sf_bench_inputs.h"
#include "sf_bench_io.h"
#include "sf_pgm.h"
#include "sf_policy.h"

int main(void)
{
    bench_io_init();
    static int16_t in[SF_BENCH_N_IN];
    static int16_t out[SF_BENCH_N_OUT];
    uint8_t n_in = sf_policy_n_in(), n_out = sf_policy_n_out();
    TCNT1 = 0;
    uint16_t t0 = TCNT1;
    uint16_t overhead = (uint16_t)(TCNT1 - t0);
    put('S');
    put_int(sf_policy_selftest());
    put_int(overhead);
    put('\n');
    for (uint16_t k = 0; k < SF_BENCH_N; k++) {
        for (uint8_t i = 0; i < SF_BENCH_N_IN; i++) {
            in[i] = SF_READ_I16(&sf_bench_in[k * SF_BENCH_N_IN + i]);
        }
        TCNT1 = 0;
        t0 = TCNT1;
        int8_t rc = sf_policy_run(in, n_in, out, n_out);
        uint16_t t = (uint16_t)(TCNT1 - t0 - overhead);
        put('O');
        put_int(rc == SF_OK ? (int32_t)t : -1);
        for (uint8_t o = 0; o < SF_BENCH_N_OUT; o++) {
            put_int(out[o]);
        }
        put('\n');
    }
    bench_io_done();
    return 0;
}
