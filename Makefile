# The README's commands. Each sets up the virtual environment it needs.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv reproduce test bench clean

# the compiled core is built by the install: a change to it reinstalls
CORE_SOURCES := CMakeLists.txt $(shell find src/core -type f)

$(STAMP): pyproject.toml $(CORE_SOURCES)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/bilateral reproduce --out runs

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks studies
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/pip install --quiet -e '.[test,bench]'
	$(BIN)/python benchmarks/bench_scenarios.py
	$(BIN)/python benchmarks/bench_urdf.py
	$(BIN)/python benchmarks/work_precision.py
	$(BIN)/python benchmarks/bench_live.py

clean:
	rm -rf $(VENV) runs
