/* Host test binary: int16 little-endian input vectors on stdin, int16 outputs on stdout.
 * Built with -Wall -Wextra -Wconversion -Werror and under ASan/UBSan by the tests. */
#include <stdint.h>
#include <stdio.h>

#include "sf_policy.h"

int main(void)
{
    int16_t in[64];
    int16_t out[8];
    uint8_t n_in = sf_policy_n_in();
    uint8_t n_out = sf_policy_n_out();
    if (n_in > 64u || n_out > 8u) {
        fprintf(stderr, "policy too wide for this test binary\n");
        return 2;
    }
    if (sf_policy_selftest() != SF_OK) {
        fprintf(stderr, "golden self-test failed\n");
        return 3;
    }
    while (fread(in, sizeof in[0], n_in, stdin) == n_in) {
        if (sf_policy_run(in, n_in, out, n_out) != SF_OK) {
            return 4;
        }
        if (fwrite(out, sizeof out[0], n_out, stdout) != n_out) {
            return 5;
        }
    }
    return 0;
}
