/* sonarfollow firmware configuration: pins, polarity, timing, fail-safe, controller choice.
 * Every value may be overridden with -D on the compiler line (the Makefile passes CFLAGS). */
#ifndef SF_CONFIG_H
#define SF_CONFIG_H

/* ---- sonars (HC-SR04), Arduino pin numbers; echo pins must be on port D (pins 0..7),
 *      which share the PCINT2 pin-change interrupt. The prior art wired pins 4, 5, 6, 7. */
#define SF_PIN_TRIG_L 4
#define SF_PIN_ECHO_L 5
#define SF_PIN_TRIG_R 6
#define SF_PIN_ECHO_R 7

/* ---- motors: PWM on Timer2 (pin 3 = OC2B left, pin 11 = OC2A right; fixed by the timer),
 *      one direction pin per side (DIR+PWM drivers); set INVERT to 1 for a reversed motor. */
#define SF_PIN_DIR_L 8
#define SF_PIN_DIR_R 12
#ifndef SF_MOTOR_INVERT_L
#define SF_MOTOR_INVERT_L 0
#endif
#ifndef SF_MOTOR_INVERT_R
#define SF_MOTOR_INVERT_R 0
#endif

/* ---- timing: must match the env (configs/env/default.yaml timing and sonar) */
#define SF_CONTROL_PERIOD_MS 60u   /* one control period: both sonars, one action */
#define SF_SECOND_SONAR_MS 30u     /* right sonar fires this long after the left one */
#define SF_ECHO_TICK_US 4u         /* one reading tick (micros() resolution at 16 MHz) */
#define SF_MAX_TICKS 5800u         /* 4.0 m at 58 us/cm; longer echoes read as "no echo" */
#define SF_NO_ECHO 0u
#define SF_ECHO_RISE_TIMEOUT_US 3000u /* a live module raises echo ~0.5 ms after the trigger */

/* ---- fail-safe */
#ifndef SF_SONAR_FAULT_MS
#define SF_SONAR_FAULT_MS 300u     /* a module silent this long: fallback */
#endif
#ifndef SF_LOST_TARGET_MS
#define SF_LOST_TARGET_MS 0u       /* no echo on either module this long: fallback (0 = off:
                                      the policy was trained to search by itself) */
#endif
#define SF_FALLBACK_STOP 0
#define SF_FALLBACK_SPATH 1
#ifndef SF_FALLBACK
#define SF_FALLBACK SF_FALLBACK_STOP
#endif

/* ---- watchdog: resets a loop that hangs for longer than this (the period is 60 ms);
 *      tests build with -DSF_TEST_HANG_AT_PERIOD=n to hang on purpose */
#define SF_WATCHDOG WDTO_250MS

/* ---- controller: the exported int8 policy, or the integer S-path controller */
#define SF_CONTROLLER_POLICY 1
#define SF_CONTROLLER_SPATH 2
#ifndef SF_CONTROLLER
#define SF_CONTROLLER SF_CONTROLLER_POLICY
#endif

/* ---- telemetry: one line per control period, see README "Telemetry" */
#define SF_TELEMETRY_BAUD 250000UL /* exact at 16 MHz with U2X */

#endif /* SF_CONFIG_H */
