# The README's two commands. Both create or reuse .venv and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test build clean bench

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

build: $(STAMP)
	$(BIN)/python build_fmus.py

run: build
	$(BIN)/rifi reproduce -o runs/reproduce

test: build
	$(BIN)/python -m pytest

bench: build
	$(BIN)/python benchmarks/bench_cosim.py

clean:
	rm -rf fmus/dist runs
