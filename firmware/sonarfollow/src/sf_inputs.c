/* The integer state machine behind the policy's inputs (sonarfollow/contract/features.py InputState). */
#include "sf_inputs.h"

void sf_inputs_reset(sf_inputs_t *st, uint16_t max_ticks)
{
    for (uint8_t i = 0; i < 2u * SF_OBS_HISTORY; i++) {
        st->hist[i] = max_ticks;
    }
    for (uint8_t s = 0; s < 2u; s++) {
        st->last[s] = max_ticks;
        st->since[s] = SF_OBS_MEMORY_PERIODS;
    }
    st->primed = 0u;
}

void sf_inputs_push(sf_inputs_t *st, uint16_t ticks_l, uint16_t ticks_r, uint16_t max_ticks)
{
    const uint16_t t[2] = {ticks_l, ticks_r};
    uint16_t pair[2];
    for (uint8_t s = 0; s < 2u; s++) {
        const uint8_t echo = t[s] > 0u && t[s] <= max_ticks;
        pair[s] = echo ? t[s] : max_ticks;
        if (echo) {
            st->since[s] = 0u;
            st->last[s] = t[s];
        } else if (st->since[s] < SF_OBS_MEMORY_PERIODS) {
            st->since[s]++;
        }
    }
    if (!st->primed) {
        for (uint8_t i = 0; i < 2u * SF_OBS_HISTORY; i += 2u) {
            st->hist[i] = pair[0];
            st->hist[i + 1u] = pair[1];
        }
        st->primed = 1u;
        return;
    }
    for (uint8_t i = 2u * SF_OBS_HISTORY - 1u; i >= 2u; i--) {
        st->hist[i] = st->hist[i - 2u];
    }
    st->hist[0] = pair[0];
    st->hist[1] = pair[1];
}
