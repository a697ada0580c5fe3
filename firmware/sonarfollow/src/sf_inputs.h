/* The policy's inputs: what the firmware remembers between periods and the int16 input vector
 * built from it, exactly as sonarfollow/contract/features.py (InputState, ObservationSpec) defines
 * them. Which features, in which order and with which gains comes from the policy header's
 * SF_OBS_FEATURES X-macro (generated from the contract at export); each feature kind's C
 * computation is one SF_FEAT_<KIND> macro of generated/sf_features.h (python -m sonarfollow.codegen). */
#ifndef SF_INPUTS_H
#define SF_INPUTS_H

#include <stdint.h>

#include "sf_policy_dims.h"

#ifdef __cplusplus
extern "C" {
#endif

#ifndef SF_OBS_HISTORY
#define SF_OBS_HISTORY 1
#endif
#ifndef SF_OBS_MEMORY_PERIODS
#define SF_OBS_MEMORY_PERIODS 50
#endif

typedef struct {
    uint16_t hist[2 * SF_OBS_HISTORY]; /* newest pair first; max_ticks = no echo */
    uint16_t last[2];                  /* each module's last echo (max_ticks before any) */
    uint8_t since[2];                  /* periods since each module last echoed, saturating */
    uint8_t primed;                    /* the first pair after a reset fills the whole history */
} sf_inputs_t;

void sf_inputs_reset(sf_inputs_t *st, uint16_t max_ticks);
/* One period's readings: ticks in 1..max_ticks are echoes, anything else (0 = none) is not. */
void sf_inputs_push(sf_inputs_t *st, uint16_t ticks_l, uint16_t ticks_r, uint16_t max_ticks);

/* The feature kinds: (state, previous PWM command, side, lag, raw_max, gain) -> int16 input, one
 * SF_FEAT_<KIND> macro each, generated from the contract's FeatureKind objects */
#include "generated/sf_features.h"

#ifdef __cplusplus
}
#endif

#endif /* SF_INPUTS_H */
