/* Parameters of the integer S-path controller: configs/agents/s_path.yaml and the robot and
 * motor of configs/env/default.yaml, in integer units. tests/firmware checks they agree. */
#ifndef SF_SPATH_PARAMS_H
#define SF_SPATH_PARAMS_H

#define SF_SP_BASELINE_MM 100L        /* sonar.baseline_m */
#define SF_SP_SAFETY_MM 500L          /* safety_distance_m */
#define SF_SP_SPEED_GAIN 3L           /* speed_gain_per_s */
#define SF_SP_VMAX_MM_S 550L          /* max_speed_m_s */
#define SF_SP_WMAX_MRAD_S 3000L       /* max_yaw_rate_rad_s */
#define SF_SP_TAN_HALF_CONE_Q10 227L  /* tan(7.5 + 5 deg) * 1024: cone_deg/2 + bearing_margin_deg */
#define SF_SP_SINGLE_COS_Q10 1015L    /* cos(7.5 deg) * 1024: single_echo_bearing_deg */
#define SF_SP_SINGLE_SIN_Q10 134L     /* sin(7.5 deg) * 1024 */
#define SF_SP_HOLD_PERIODS 5          /* hold_s / control period */
#define SF_SP_SEARCH_X_MM 1000L       /* search_point_m */
#define SF_SP_SEARCH_Y_MM 1000L
#define SF_SP_SEARCH_V_MM_S 250L      /* search_speed_m_s */
#define SF_SP_PERIOD_MS 60L
#define SF_SP_HALF_TRACK_MM 100L      /* robot.half_track_m */
#define SF_SP_WHEEL_R_MM 40L          /* robot.wheel_radius_m */
/* duty = (G k_e w + R tau / (eta G k_t)) / V in PWM units (255 = full):
 * PWM per wheel rad/s = 255 * 36 * 0.01768 / 12 = 13.525 -> Q8: 3462;
 * rolling feed-forward = 255 * 5 * (0.05*2.5*9.81*0.04/2) / (0.8*36*0.01768) / 12 = 5.1 PWM */
#define SF_SP_PWM_PER_RAD_S_Q8 3462L
#define SF_SP_PWM_ROLL 5L
#define SF_SP_TICK_UM 690L            /* mm per tick * 1000: 4 us / 58 us/cm * 10 = 0.6897 mm */

#endif /* SF_SPATH_PARAMS_H */
