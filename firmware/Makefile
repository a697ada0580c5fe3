# Firmware for ATmega328P boards, built with Debian's avr-gcc, avr-libc and Arduino core
# through arduino-mk — no downloads.
#
#   make                      the policy build for the default board, uno (build-policy/) + size check
#   make BOARD=hercules       Seeed's Hercules controller (build-policy-hercules/); boards and their
#                             wiring: sonarfollow/contract/board.py BOARDS
#   make CONTROLLER=spath     the integer S-path build (build-spath/, build-spath-hercules/)
#   make BRINGUP=1            wiring checks over the serial line instead of a controller (build-*-bringup/)
#   make POLICY=/path/to/sf_policy_data.h   build another exported policy
#   make BUILD=/some/dir      build elsewhere (tests do)
#   make upload PORT=/dev/ttyACM0           flash with avrdude, at the board's bootloader's baud
#   make sim                  the simavr harness for the board (sim/harness-<board>)

CONTROLLER ?= policy
BOARD      ?= uno
FALLBACK   ?= stop
BRINGUP    ?= 0
SUFFIX     := $(if $(filter-out uno,$(BOARD)),-$(BOARD))$(if $(filter 1,$(BRINGUP)),-bringup)
BUILD      ?= build-$(CONTROLLER)$(SUFFIX)
# override: also when BUILD is given (maybe relative) on the command line
override BUILD := $(abspath $(BUILD))
PORT       ?= /dev/ttyACM0
POLICY     ?=
EXTRA_DEFS ?=

# the Python that knows the contract (the project's venv when there is one)
PYTHON ?= $(firstword $(wildcard $(abspath ../.venv/bin/python)) python3)
# hard limits of the board (flash after its bootloader), the project's goals for the build, the
# bootloader's baud: from sonarfollow/contract/board.py
# (contract/board.py imports nothing of the package: read by path, in a checkout or a wheel's copy)
CONTRACT_DIR := $(firstword $(wildcard $(abspath ../src/sonarfollow/contract) $(abspath ../contract)))
CHIP := $(shell $(PYTHON) -c "import sys; sys.path.insert(0, '$(CONTRACT_DIR)'); \
  from board import UNO as c, board; b = board('$(BOARD)'); \
  print(b.sketch_flash_b, c.sram_b, c.firmware_flash_goal_b, c.firmware_sram_goal_b, b.upload_baud, \
        b.flash_budget_b, c.sram_budget_b)" 2>/dev/null)
ifneq ($(words $(CHIP)),7)
BOARD_ERROR := BOARD=$(BOARD): not a board of sonarfollow/contract/board.py BOARDS (or $(PYTHON) cannot read the contract)
endif
FLASH_LIMIT ?= $(word 1,$(CHIP))
SRAM_LIMIT  ?= $(word 2,$(CHIP))
FLASH_GOAL  ?= $(word 3,$(CHIP))
SRAM_GOAL   ?= $(word 4,$(CHIP))
UPLOAD_BAUD ?= $(word 5,$(CHIP))
FLASH_BUDGET ?= $(word 6,$(CHIP))
SRAM_BUDGET  ?= $(word 7,$(CHIP))

DEFS := -DSF_CONTROLLER=SF_CONTROLLER_$(shell echo $(CONTROLLER) | tr a-z A-Z) \
        -DSF_BOARD=1 -DSF_BOARD_$(shell echo $(BOARD) | tr a-z A-Z) \
        -DSF_FALLBACK=SF_FALLBACK_$(shell echo $(FALLBACK) | tr a-z A-Z) -DSF_BRINGUP=$(BRINGUP) $(EXTRA_DEFS)
ifneq ($(POLICY),)
DEFS += -I$(BUILD)/policy
endif
ifeq ($(BRINGUP),1)
# the bring-up period replaces the controller's: its state and cycle counter go unused
DEFS += -Wno-unused-variable -Wno-unused-function
endif

ELF := $(BUILD)/sonarfollow.elf

.PHONY: all board build size upload sim clean bench-requant contract
all: size

# the headers shared with Python must be what the contract generates: stop loudly if not
contract:
	@cd .. && $(PYTHON) -m sonarfollow.codegen --check >/dev/null || { \
	  cd .. && $(PYTHON) -m sonarfollow.codegen --check; exit 1; }

board:
ifneq ($(BOARD_ERROR),)
	@echo "$(BOARD_ERROR)" >&2; exit 1
endif

build: contract board
	@mkdir -p $(dir $(abspath $(BUILD)))
ifneq ($(POLICY),)
	@mkdir -p $(BUILD)/policy && cp $(POLICY) $(BUILD)/policy/sf_policy_data.h
endif
	$(MAKE) --no-print-directory -C sonarfollow -f ../arduino.mk OBJDIR=$(BUILD) SF_DEFS="$(DEFS)" \
	  MONITOR_PORT=$(PORT) >$(BUILD).log 2>&1 || { mkdir -p $(BUILD); tail -40 $(BUILD).log; exit 1; }

size: build
	@$(PYTHON) tools/size.py $(ELF) --flash-limit $(FLASH_LIMIT) --sram-limit $(SRAM_LIMIT) \
	  --flash-goal $(FLASH_GOAL) --sram-goal $(SRAM_GOAL) --flash-budget $(FLASH_BUDGET) --sram-budget $(SRAM_BUDGET)

# uno: Optiboot at 115200, reset by the board's USB-serial chip. hercules: no USB-serial chip of
# its own; an FTDI-style 5 V adapter (GND, 5V, TX->RX, RX->TX, DTR->reset through 100 nF) to the
# ATmegaBOOT (Duemilanove / Pro 16 MHz) bootloader at 57600: make BOARD=hercules upload PORT=/dev/ttyUSB0
upload: size
	avrdude -p atmega328p -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$(BUILD)/sonarfollow.hex:i

# where the harness goes (an installed package's copy of these sources is read-only: the caller
# names a folder of its own)
SIM_DIR ?= sim
sim: $(SIM_DIR)/harness-$(BOARD)

$(SIM_DIR)/harness-%: sim/harness.c sonarfollow/src/generated/sf_contract.h sonarfollow/src/generated/sf_board_%.h
	@mkdir -p $(SIM_DIR)
	$(CC) -O2 -Wall -Wextra -Werror -Isonarfollow/src/generated -DSF_BOARD_HEADER='"sf_board_$*.h"' \
	  -o $@ $< $$(pkg-config --cflags --libs simavr) -lelf

clean:
	rm -rf build-* sim/harness sim/harness-*

# requantisation candidates on the ATmega328P (cycles, via simavr's UART console)
bench-requant:
	avr-gcc -mmcu=atmega328p -Os -std=gnu11 -Isonarfollow/src bench/requant.c sonarfollow/src/sf_mlp.c -o $(BUILD)-requant.elf
	timeout 20 simavr -m atmega328p -f 16000000 $(BUILD)-requant.elf 2>&1 | head -1
