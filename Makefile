# The README's commands. Each sets up the virtual environment it needs.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv reproduce test sanitize bench clean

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
	$(BIN)/python -m pytest -q -n 2 -m "not realtime"
	$(BIN)/python -m pytest -q -m realtime
	$(MAKE) sanitize

# the compiled core once more with AddressSanitizer and UndefinedBehaviorSanitizer, driven by
# tests/sanitized_core.py (the sanitizers' runtime preloaded into the interpreter)
SANITIZE_BUILD := build/sanitize
sanitize: $(STAMP)
	cmake -S . -B $(SANITIZE_BUILD) -DSKBUILD_PROJECT_NAME=bilateral -DBILATERAL_SANITIZE=ON \
	  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DPython_EXECUTABLE=$(abspath $(BIN)/python) \
	  -Dnanobind_DIR=$$($(BIN)/python -m nanobind --cmake_dir) > /dev/null
	cmake --build $(SANITIZE_BUILD) -j 2 > /dev/null
	$(BIN)/python tests/sanitized_core.py --write-cases $(SANITIZE_BUILD)/closed_loops.npz
	LD_PRELOAD="$$(g++ -print-file-name=libasan.so) $$(g++ -print-file-name=libstdc++.so)" ASAN_OPTIONS=detect_leaks=0 \
	  $(BIN)/python tests/sanitized_core.py $(SANITIZE_BUILD)

bench: $(STAMP)
	$(BIN)/pip install --quiet -e '.[test,bench]'
	$(BIN)/python benchmarks/bench_scenarios.py
	$(BIN)/python benchmarks/bench_cold_start.py
	$(BIN)/python benchmarks/bench_side.py
	$(BIN)/python benchmarks/work_precision.py
	$(BIN)/python benchmarks/bench_live.py

clean:
	rm -rf $(VENV) runs build
