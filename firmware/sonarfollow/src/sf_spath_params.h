/* Parameters of the integer S-path controller: configs/agents/s_path.yaml and the robot and
 * motor of configs/env/default.yaml, in integer units. tests/firmware checks they agree. */
#ifndef SF_SPATH_PARAMS_H
#define SF_SPATH_PARAMS_H

#include <stdint.h>

/* INT32_C: 32-bit on the AVR (where int is 16 bits) and on the host alike */

#define SF_SP_BASELINE_MM INT32_C(100)        /* sonar.baseline_m */
#define SF_SP_SAFETY_MM INT32_C(500)          /* safety_distance_m */
#define SF_SP_SPEED_GAIN INT32_C(3)           /* speed_gain_per_s */
#define SF_SP_VMAX_MM_S INT32_C(550)          /* max_speed_m_s */
#define SF_SP_WMAX_MRAD_S INT32_C(3000)       /* max_yaw_rate_rad_s */
#define SF_SP_TAN_HALF_CONE_Q10 INT32_C(227)  /* tan(7.5 + 5 deg) * 1024: cone_deg/2 + bearing_margin_deg */
#define SF_SP_SINGLE_COS_Q10 INT32_C(1015)    /* cos(7.5 deg) * 1024: single_echo_bearing_deg */
#define SF_SP_SINGLE_SIN_Q10 INT32_C(134)     /* sin(7.5 deg) * 1024 */
#define SF_SP_HOLD_PERIODS 5          /* hold_s / control period */
#define SF_SP_SEARCH_X_MM INT32_C(1000)       /* search_point_m */
#define SF_SP_SEARCH_Y_MM INT32_C(1000)
#define SF_SP_SEARCH_V_MM_S INT32_C(250)      /* search_speed_m_s */
#define SF_SP_PERIOD_MS INT32_C(60)
#define SF_SP_HALF_TRACK_MM INT32_C(100)      /* robot.half_track_m */
#define SF_SP_WHEEL_R_MM INT32_C(40)          /* robot.wheel_radius_m */
/* duty = (G k_e w + R tau / (eta G k_t)) / V in PWM units (255 = full):
 * PWM per wheel rad/s = 255 * 36 * 0.01768 / 12 = 13.525 -> Q8: 3462;
 * rolling feed-forward = 255 * 5 * (0.05*2.5*9.81*0.04/2) / (0.8*36*0.01768) / 12 = 5.1 PWM */
#define SF_SP_PWM_PER_RAD_S_Q8 INT32_C(3462)
#define SF_SP_PWM_ROLL INT32_C(5)
#define SF_SP_SUB INT32_C(4)          /* triangulation works in 1/4 mm (squares of 4 m fit int32) */
#define SF_SP_TICK_UM INT32_C(690)            /* mm per tick * 1000: 4 us / 58 us/cm * 10 = 0.6897 mm */

#endif /* SF_SPATH_PARAMS_H */
