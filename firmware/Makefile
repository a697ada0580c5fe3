# Firmware for the Arduino Uno (ATmega328P), built with Debian's avr-gcc, avr-libc and
# Arduino core through arduino-mk — no downloads.
#
#   make                      the policy build (build-policy/sonarfollow.{elf,hex}) + size check
#   make CONTROLLER=spath     the integer S-path build (build-spath/)
#   make POLICY=/path/to/sf_policy_data.h   build another exported policy
#   make BUILD=/some/dir      build elsewhere (tests do)
#   make upload PORT=/dev/ttyACM0           flash with avrdude
#   make sim                  the simavr harness (sim/harness) for the binary in the loop

CONTROLLER ?= policy
FALLBACK   ?= stop
BUILD      ?= build-$(CONTROLLER)
# override: also when BUILD is given (maybe relative) on the command line
override BUILD := $(abspath $(BUILD))
PORT       ?= /dev/ttyACM0
POLICY     ?=
EXTRA_DEFS ?=

# hard limits of the Uno, and the project's goals for the policy build
FLASH_LIMIT ?= 32256
SRAM_LIMIT  ?= 2048
FLASH_GOAL  ?= 8192
SRAM_GOAL   ?= 512

DEFS := -DSF_CONTROLLER=SF_CONTROLLER_$(shell echo $(CONTROLLER) | tr a-z A-Z) \
        -DSF_FALLBACK=SF_FALLBACK_$(shell echo $(FALLBACK) | tr a-z A-Z) $(EXTRA_DEFS)
ifneq ($(POLICY),)
DEFS += -I$(BUILD)/policy
endif

ELF := $(BUILD)/sonarfollow.elf

.PHONY: all build size upload sim clean bench-requant
all: size

build:
ifneq ($(POLICY),)
	@mkdir -p $(BUILD)/policy && cp $(POLICY) $(BUILD)/policy/sf_policy_data.h
endif
	$(MAKE) --no-print-directory -C sonarfollow -f ../arduino.mk OBJDIR=$(BUILD) SF_DEFS="$(DEFS)" \
	  MONITOR_PORT=$(PORT) >$(BUILD).log 2>&1 || { mkdir -p $(BUILD); tail -40 $(BUILD).log; exit 1; }

size: build
	@python3 tools/size.py $(ELF) --flash-limit $(FLASH_LIMIT) --sram-limit $(SRAM_LIMIT) \
	  --flash-goal $(FLASH_GOAL) --sram-goal $(SRAM_GOAL)

upload: size
	avrdude -p atmega328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$(BUILD)/sonarfollow.hex:i

sim: sim/harness

sim/harness: sim/harness.c
	$(CC) -O2 -Wall -Wextra -Werror -o $@ $< $$(pkg-config --cflags --libs simavr) -lelf

clean:
	rm -rf build-* sim/harness

# requantisation candidates on the ATmega328P (cycles, via simavr's UART console)
bench-requant:
	avr-gcc -mmcu=atmega328p -Os -std=gnu11 -Isonarfollow/src bench/requant.c sonarfollow/src/sf_mlp.c -o $(BUILD)-requant.elf
	timeout 20 simavr -m atmega328p -f 16000000 $(BUILD)-requant.elf 2>&1 | head -1
