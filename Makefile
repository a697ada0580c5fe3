# sonarfollow — one command for the main job, one for the tests. Both set up a fresh machine:
# Debian packages (the AVR toolchain, simavr, arduino-mk) and a .venv with the Python deps.

PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
APT_PKGS := gcc-avr avr-libc binutils-avr simavr libsimavr-dev avrdude arduino-mk pkg-config libelf-dev postgresql
STAMP   := $(VENV)/.installed
# the compiled physics core (envs/_core.c), rebuilt in place when it changes
CORE_STAMP := $(VENV)/.core

.PHONY: run quick test bench firmware deps venv core clean

run: deps venv core       ## the whole job: baseline, train, evaluate, export, firmware in the loop
	$(BIN)/sonarfollow run $(ARGS)

quick: deps venv core     ## the whole job with tiny budgets (< 3 min)
	$(BIN)/sonarfollow run --quick $(ARGS)

test: deps venv core      ## the test suite (the compiled core required: its tests must not skip here)
	SONARFOLLOW_CORE=compiled $(BIN)/python -m pytest $(ARGS)

bench: venv core
	$(BIN)/sonarfollow bench

core:                     ## the compiled physics core (pip install -e builds it too; this rebuilds it after an edit)
	@ls envs/_core*.so >/dev/null 2>&1 || rm -f $(CORE_STAMP)   # a deleted build is rebuilt
	@$(MAKE) --no-print-directory $(CORE_STAMP)

$(CORE_STAMP): $(STAMP) envs/_core.c envs/_sonar.c envs/_period.c envs/_batch.c envs/_core.h envs/core.py setup.py
	$(BIN)/python setup.py -q build_ext --inplace
	touch $@

firmware: deps
	$(MAKE) -C firmware

deps:                     ## Debian packages (as root, or with sudo)
	@missing=$$(for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages: $$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[onnx,sweep,test,video,zoo]'
	touch $@

clean:
	rm -rf $(VENV) runs results firmware/build-* *.egg-info build envs/_core.*.so
