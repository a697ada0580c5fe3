/* sonarfollow firmware configuration: the shared contract, polarity, fail-safe, controller choice.
 * Values marked #ifndef may be overridden with -D on the compiler line (the Makefile passes them). */
#ifndef SF_CONFIG_H
#define SF_CONFIG_H

/* ---- shared with the Python side, generated from sonarfollow/contract and the configs (python -m sonarfollow.codegen):
 *      timing and scales (sf_contract.h), the board's pins and timers (sf_board_<name>.h) */
#include "generated/sf_contract.h"
#if defined(SF_BOARD_HERCULES)
#include "generated/sf_board_hercules.h"
#elif defined(SF_BOARD_UNO) || !defined(SF_BOARD)
#include "generated/sf_board_uno.h" /* the default board (make BOARD=uno) */
#else
#error "unknown SF_BOARD (see sonarfollow/contract/board.py BOARDS)"
#endif

/* ---- motors: set INVERT to 1 for a reversed motor */
#ifndef SF_MOTOR_INVERT_L
#define SF_MOTOR_INVERT_L 0
#endif
#ifndef SF_MOTOR_INVERT_R
#define SF_MOTOR_INVERT_R 0
#endif

/* ---- bring-up: make BRINGUP=1 builds wiring checks instead of the controller (sf_app.c) */
#ifndef SF_BRINGUP
#define SF_BRINGUP 0
#endif
#define SF_BRINGUP_PWM 100         /* command of the wheel under test (of 255) */
#define SF_BRINGUP_STEP_PERIODS 17u /* each motor direction is driven this many periods (~1 s) */
#define SF_BRINGUP_SONAR_PERIODS 50u /* then both sonars are read this many periods (3 s) */

/* ---- the firmware's own (not shared with Python) */
#define SF_ECHO_RISE_TIMEOUT_US 3000u /* a live module raises echo ~0.5 ms after the trigger */
#if SF_ECHO_TICK_US != 4u
#error "echoes are timed with micros(), whose resolution at 16 MHz is 4 us"
#endif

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
