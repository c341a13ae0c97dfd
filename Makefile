# lbmpc: every user-facing target does its own set-up, idempotently (a second run skips finished steps).
#   make demo   set up, then run the main job on its built-in defaults (results/)
#   make test   set up, then run every test: C++ (ctest), C++ under ASan+UBSan, pytest, ruff
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMPS := $(VENV)/.lbmpc-stamps
BUILD := build/release
ASAN_BUILD := build/asan
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
APT_PACKAGES := libeigen3-dev libgtest-dev nlohmann-json3-dev
OSQP_MARKER := third_party/osqp-0.6.7.post3/osqp_sources/src/osqp.c
CPP_SOURCES := $(shell find cpp tests/cpp bench cmake -type f 2>/dev/null) CMakeLists.txt pyproject.toml
export MPLBACKEND := Agg

.PHONY: demo test setup build system-deps osqp-sources test-cpp test-asan test-python lint bench bench-lstm bench-cache clean

demo: build
	$(VENV)/bin/lbmpc reproduce --config configs/paper.toml --out results

test: build test-cpp test-asan test-python lint

setup: system-deps $(STAMPS)/python-deps osqp-sources

build: setup $(BUILD)/.installed

# ---- Debian packages (root; apt-get update first), skipped when already installed ----------------
system-deps:
	@n=$$(dpkg-query -W -f='$${Status}\n' $(APT_PACKAGES) 2>/dev/null | grep -c '^install ok installed$$'); \
	if [ "$$n" != "$(words $(APT_PACKAGES))" ]; then \
	  echo "installing Debian packages: $(APT_PACKAGES)"; \
	  SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(APT_PACKAGES); \
	fi

# ---- virtual environment with pinned torch (constraints.txt) ----------------------------------
$(VPY):
	$(PYTHON) -m venv $(VENV)

$(STAMPS)/python-deps: $(VPY) constraints.txt pyproject.toml
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -c constraints.txt \
	  "torch==2.13.0" numpy safetensors tqdm matplotlib \
	  pytest scipy clarabel ruff \
	  scikit-build-core pybind11 cmake ninja setuptools setuptools_scm wheel
	@mkdir -p $(STAMPS) && touch $@

# ---- OSQP C sources (vendored build; fetched and checksum-verified, never committed) ----------
osqp-sources: $(OSQP_MARKER)
$(OSQP_MARKER): | $(STAMPS)/python-deps
	scripts/fetch_osqp.sh $(VPY)

# ---- the package (editable: Python files from python/, _core built in $(BUILD)) -------------
$(BUILD)/.installed: $(CPP_SOURCES) $(STAMPS)/python-deps $(OSQP_MARKER)
	$(VPY) -m pip install --quiet --no-build-isolation --no-deps -e . \
	  -Cbuild-dir=$(BUILD) -Ccmake.define.LBMPC_BUILD_TESTS=ON -Ccmake.define.LBMPC_BUILD_BENCH=ON \
	  -Cbuild.verbose=false
	@touch $@

# ---- tests --------------------------------------------------------------------------------------
test-cpp: build
	$(VENV)/bin/ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

test-asan: setup $(ASAN_BUILD)/.built
	$(VENV)/bin/ctest --test-dir $(ASAN_BUILD) --output-on-failure -j $(JOBS)

$(ASAN_BUILD)/.built: $(CPP_SOURCES) $(OSQP_MARKER)
	$(VENV)/bin/cmake -S . -B $(ASAN_BUILD) -G Ninja -DCMAKE_MAKE_PROGRAM=$(abspath $(VENV)/bin/ninja) \
	  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1" -DLBMPC_SANITIZE=ON -DLBMPC_BUILD_PYTHON=OFF -DLBMPC_BUILD_TESTS=ON
	$(VENV)/bin/cmake --build $(ASAN_BUILD) -j $(JOBS)
	@touch $@

test-python: build
	$(VPY) -m pytest -q

lint: $(STAMPS)/python-deps
	$(VENV)/bin/ruff check python tests bench scripts examples
	$(VENV)/bin/ruff format --check python tests bench scripts examples

# ---- benchmarks (never part of the tests) -------------------------------------------------------
bench: build $(BUILD)/bench/circle_reference.csv
	$(BUILD)/bench/step_latency --reference $(BUILD)/bench/circle_reference.csv

# The bench's task: the default circle and its feasible reference (computed once per build, about 5 s).
$(BUILD)/bench/circle_reference.csv: bench/make_circle_reference.py $(BUILD)/.installed
	$(VPY) bench/make_circle_reference.py $@

bench-lstm: build
	$(BUILD)/bench/lstm_latency && $(VPY) bench/lstm_vs_torch.py --build $(BUILD)

bench-cache: build
	$(BUILD)/bench/cache_bypass

clean:
	rm -rf build $(VENV)/.lbmpc-stamps
