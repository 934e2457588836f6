# The README's two commands. Both create or reuse .venv and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SYSDEPS := $(VENV)/.sysdeps

.PHONY: run test build clean bench faults

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The FMUs' loader (fmus/native/rifi_loader.c) and the tests' C FMI host need a C compiler
# and Python's headers, the plant's compiled loop (plant/native) a C++ compiler: installed
# from Debian's packages when missing (as root).
$(SYSDEPS): | $(BIN)/python
	@need=""; command -v cc >/dev/null 2>&1 || need="gcc libc6-dev"; \
	command -v g++ >/dev/null 2>&1 || command -v c++ >/dev/null 2>&1 || need="$$need g++"; \
	$(BIN)/python -c "import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()['include'], 'Python.h')))" || need="$$need python3-dev"; \
	if [ -n "$$need" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$need; \
	  else echo "rifi needs: $$need (a C compiler and Python's headers)" >&2; exit 1; fi; \
	fi
	touch $@

build: $(STAMP) $(SYSDEPS)
	$(BIN)/python build_fmus.py

run: build
	$(BIN)/rifi reproduce -o runs/reproduce

test: build
	$(BIN)/python -m pytest

# the fault suite's slow cases (signals at every moment, full disks, orphans); `make test`
# runs the fast ones
faults: build
	$(BIN)/python -m pytest -m slow tests

bench: build
	$(BIN)/python benchmarks/bench_cosim.py
	$(BIN)/python benchmarks/bench_memory.py

clean:
	rm -rf fmus/dist runs
