# lbmpc: every user-facing target does its own set-up, idempotently (a second run skips finished steps).
#   make demo   set up, then run the main job on its built-in defaults (results/)
#   make test   set up, then run every test: C++ (ctest), C++ under ASan+UBSan, pytest, ruff, and the packaging and
#               endurance checks: C++ install + example, sdist -> wheel -> fresh venv, soak (10^4 steps), fuzz (60 s)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMPS := $(VENV)/.lbmpc-stamps
BUILD := build/release
ASAN_BUILD := build/asan
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
APT_PACKAGES := libeigen3-dev libgtest-dev nlohmann-json3-dev clang libclang-rt-dev
# The OSQP sources: URL, SHA-256 and folder are defined once, in cmake/osqp_sources.cmake.
OSQP_MARKER := third_party/$(shell sed -n 's/^set(LBMPC_OSQP_SOURCE_SUBDIR "\(.*\)").*/\1/p' cmake/osqp_sources.cmake)/src/osqp.c
CPP_SOURCES := $(shell find cpp tests/cpp bench cmake -type f 2>/dev/null) CMakeLists.txt pyproject.toml
PACKAGE_SOURCES := $(CPP_SOURCES) $(shell find python -name '*.py' -o -name '*.pyi' 2>/dev/null) README.md
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' pyproject.toml)
SDIST := dist/lbmpc-$(VERSION).tar.gz
SDIST_CHECK := build/sdist-check
INSTALL_PREFIX := build/install
EXAMPLE_BUILD := build/example
FUZZ_BUILD := build/fuzz
FUZZ_SECONDS ?= 300
CMAKE_NINJA = $(VENV)/bin/cmake -G Ninja -DCMAKE_MAKE_PROGRAM=$(abspath $(VENV)/bin/ninja)
export MPLBACKEND := Agg

.PHONY: demo test setup build system-deps osqp-sources test-cpp test-asan test-python lint test-install test-sdist \
  test-soak test-fuzz sdist soak fuzz bench bench-lstm clean

# The recommended recipe (configs/recommended.toml) and the paper's (configs/paper.toml, with a 2 x 64 LSTM instead of
# 2 x 512 to stay within minutes) on seed 0 at levels 0.2 and 0.4, on the paper's plants (parametric) and on plants
# with joint friction: results/recommended, results/paper_lstm64 and their side-by-side table results/ablation.md.
# Full runs: README "What make demo does".
demo: build
	$(VPY) scripts/ablation.py --seeds 1 --only recommended paper_lstm64 --plants parametric friction --workers $(JOBS) \
	  --out results --progress

test: build test-cpp test-asan test-python lint test-install test-sdist test-soak test-fuzz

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

$(STAMPS)/python-deps: $(VPY) constraints.txt pyproject.toml Makefile
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -c constraints.txt \
	  "torch==2.13.0" numpy safetensors tqdm matplotlib \
	  pytest scipy clarabel ruff ray \
	  scikit-build-core pybind11 cmake ninja build
	@mkdir -p $(STAMPS) && touch $@

# ---- OSQP C sources (vendored build; fetched and checksum-verified, never committed) ----------
# The same fetch that CMake runs when it configures without them (pip install . on a clean clone).
osqp-sources: $(OSQP_MARKER)
$(OSQP_MARKER): | $(STAMPS)/python-deps
	$(VENV)/bin/cmake -P cmake/fetch_osqp.cmake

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
	$(CMAKE_NINJA) -S . -B $(ASAN_BUILD) \
	  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1" -DLBMPC_SANITIZE=ON -DLBMPC_BUILD_PYTHON=OFF -DLBMPC_BUILD_TESTS=ON
	$(VENV)/bin/cmake --build $(ASAN_BUILD) -j $(JOBS)
	@touch $@

test-python: build
	$(VPY) -m pytest -q

lint: $(STAMPS)/python-deps
	$(VENV)/bin/ruff check python tests bench scripts examples fuzz
	$(VENV)/bin/ruff format --check python tests bench scripts examples fuzz

# ---- C++ package: cmake --install of the release build, the example built against it with the consumer's own
# default flags (no -march, no -O), its inputs compared with the same loop in Python; then issue 12's plain-g++
# program: without Eigen's alignment definitions it must not compile, with them it must match -march=native.
$(INSTALL_PREFIX)/.installed: $(BUILD)/.installed
	rm -rf $(INSTALL_PREFIX)
	$(VENV)/bin/cmake --install $(BUILD) --prefix $(INSTALL_PREFIX)
	@touch $@

$(EXAMPLE_BUILD)/.built: $(INSTALL_PREFIX)/.installed $(wildcard examples/cpp/*)
	$(CMAKE_NINJA) -S examples/cpp -B $(EXAMPLE_BUILD) -DCMAKE_PREFIX_PATH=$(abspath $(INSTALL_PREFIX))
	$(VENV)/bin/cmake --build $(EXAMPLE_BUILD)
	@touch $@

PLAIN_GXX = g++ -std=c++17 -O1 -I$(INSTALL_PREFIX)/include -I/usr/include/eigen3 tests/cpp/install_consumer_plain_flags.cpp \
  $(INSTALL_PREFIX)/lib/liblbmpc_core.a $(INSTALL_PREFIX)/lib/liblbmpc_osqp.a -ldl -lm
EIGEN_ABI = -DEIGEN_MAX_ALIGN_BYTES=64 -DEIGEN_MAX_STATIC_ALIGN_BYTES=64

test-install: $(EXAMPLE_BUILD)/.built
	$(VPY) -c "import lbmpc; lbmpc.Lstm.random(hidden=32, seed=1, output_scale=1e-4, \
	  nominal_fingerprint=lbmpc.ArmParams().fingerprint()).save('$(EXAMPLE_BUILD)/model.safetensors')"
	$(EXAMPLE_BUILD)/arm_lbmpc $(EXAMPLE_BUILD)/model.safetensors --seconds 3 --trace $(EXAMPLE_BUILD)/trace.json
	$(VPY) examples/cpp/compare_with_python.py $(EXAMPLE_BUILD)/model.safetensors $(EXAMPLE_BUILD)/trace.json
	@if $(PLAIN_GXX) -o $(EXAMPLE_BUILD)/plain_no_abi 2> $(EXAMPLE_BUILD)/plain_no_abi.log; then \
	  echo "error: the plain-g++ consumer compiled without Eigen's alignment definitions"; exit 1; fi
	@grep -q "lbmpc: compile every file that includes Eigen with" $(EXAMPLE_BUILD)/plain_no_abi.log
	@echo "plain g++ without the definitions: refused at compile time (lbmpc/eigen_abi.hpp)"
	$(PLAIN_GXX) $(EIGEN_ABI) -o $(EXAMPLE_BUILD)/plain
	$(PLAIN_GXX) $(EIGEN_ABI) -march=native -o $(EXAMPLE_BUILD)/plain_native
	$(EXAMPLE_BUILD)/plain > $(EXAMPLE_BUILD)/plain.txt && $(EXAMPLE_BUILD)/plain_native > $(EXAMPLE_BUILD)/plain_native.txt
	cmp $(EXAMPLE_BUILD)/plain.txt $(EXAMPLE_BUILD)/plain_native.txt
	@echo "plain g++ with the definitions: same 50 inputs as with -march=native"

# ---- Python package from its sdist: the sdist (carrying the OSQP sources), a wheel built from it in pip's isolated
# build environment with downloads of the sources turned off, installed in a fresh venv, a closed loop run there.
# (python -P: without it, "-m build" would import the build/ folder.)
sdist: $(SDIST)
$(SDIST): $(PACKAGE_SOURCES) $(STAMPS)/python-deps $(OSQP_MARKER)
	rm -f $@ && $(VPY) -P -m build --sdist --outdir dist . > build/sdist.log 2>&1 || { cat build/sdist.log; exit 1; }
	@tar -tzf $@ | grep -q "/third_party/.*/osqp_sources/src/osqp.c" || { echo "error: $@ lacks the OSQP sources"; exit 1; }
	@echo "built $@ ($$(du -k $@ | cut -f1) KiB, with the OSQP sources)"

$(SDIST_CHECK)/.installed: $(SDIST) constraints.txt
	rm -rf $(SDIST_CHECK) && $(PYTHON) -m venv $(SDIST_CHECK)/venv
	$(SDIST_CHECK)/venv/bin/pip wheel --quiet --no-deps -w $(SDIST_CHECK)/wheel -Ccmake.define.LBMPC_OSQP_DOWNLOAD=OFF $(SDIST)
	$(SDIST_CHECK)/venv/bin/pip install --quiet -c constraints.txt $(SDIST_CHECK)/wheel/lbmpc-$(VERSION)-*.whl
	@touch $@

test-sdist: $(SDIST_CHECK)/.installed
	cd $(SDIST_CHECK) && venv/bin/python -c "import lbmpc, sys; print('lbmpc', lbmpc.__version__, 'from', lbmpc.__file__); \
	  sys.exit('lbmpc' not in lbmpc._core.__file__ or 'venv/lib' not in lbmpc._core.__file__)"
	cd $(SDIST_CHECK) && venv/bin/python $(abspath examples/closed_loop.py)

# ---- endurance: soak (make soak: 10^6 steps, results/soak.json; the tests: 10^4) and fuzzing of the weight reader --
soak: build
	@mkdir -p results
	$(BUILD)/bench/soak --steps 1000000 --episode-steps 2000 --blocks 10 | tee results/soak.json

test-soak: build
	$(BUILD)/bench/soak --steps 10000 --episode-steps 1000 --blocks 5

$(FUZZ_BUILD)/.built: $(CPP_SOURCES) $(wildcard fuzz/*) $(OSQP_MARKER) | system-deps
	$(CMAKE_NINJA) -S . -B $(FUZZ_BUILD) -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
	  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" \
	  -DLBMPC_BUILD_PYTHON=OFF -DLBMPC_BUILD_FUZZ=ON
	$(VENV)/bin/cmake --build $(FUZZ_BUILD) --target lstm_load_fuzzer -j $(JOBS)
	@touch $@

$(FUZZ_BUILD)/seeds/.made: fuzz/make_corpus.py $(BUILD)/.installed
	rm -rf $(FUZZ_BUILD)/seeds && $(VPY) fuzz/make_corpus.py $(FUZZ_BUILD)/seeds
	@touch $@

# FUZZ_SECONDS of libFuzzer (ASan + UBSan) on the seeds plus build/fuzz/corpus (kept between runs); a crash, leak,
# sanitizer report or timeout stops it with the input in build/fuzz/artifacts/ and fails.
fuzz: $(FUZZ_BUILD)/.built $(FUZZ_BUILD)/seeds/.made
	@mkdir -p $(FUZZ_BUILD)/corpus $(FUZZ_BUILD)/artifacts
	set -o pipefail; $(FUZZ_BUILD)/fuzz/lstm_load_fuzzer -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 \
	  -timeout=10 -rss_limit_mb=2048 -dict=fuzz/safetensors.dict -artifact_prefix=$(FUZZ_BUILD)/artifacts/ \
	  $(FUZZ_BUILD)/corpus $(FUZZ_BUILD)/seeds 2>&1 | tee $(FUZZ_BUILD)/last_run.log | grep -v -e '^#[0-9]' -e '" # Uses: '
	@awk '/stat::number_of_executed_units/ {n=$$2} /stat::average_exec_per_sec/ {r=$$2} \
	  END {printf "fuzz: %d executions in $(FUZZ_SECONDS) s (%d/s), 0 crashes\n", n, r}' $(FUZZ_BUILD)/last_run.log

test-fuzz:
	$(MAKE) --no-print-directory fuzz FUZZ_SECONDS=60

# ---- benchmarks (never part of the tests) -------------------------------------------------------
bench: build $(BUILD)/bench/circle_reference.csv
	$(BUILD)/bench/step_latency --reference $(BUILD)/bench/circle_reference.csv

# The bench's task: the default circle and its feasible reference (computed once per build, about 5 s).
$(BUILD)/bench/circle_reference.csv: bench/make_circle_reference.py $(BUILD)/.installed
	$(VPY) bench/make_circle_reference.py $@

bench-lstm: build
	$(BUILD)/bench/lstm_latency && $(VPY) bench/lstm_vs_torch.py --build $(BUILD)

clean:
	rm -rf build dist $(VENV)/.lbmpc-stamps
