// sonarfollow: follow a robot with two HC-SR04 sonars (Arduino Uno, ATmega328P).
// Open this folder in the Arduino IDE, or build with `make -C firmware` (arduino-mk).
// Configuration: src/sf_config.h. The policy: src/generated/sf_policy_data.h, written by
// `sonarfollow export --out firmware/sonarfollow/src/generated`.
#include "src/sf_app.h"

void setup() { sf_app_setup(); }

void loop() { sf_app_period(); }
