# Frazil: top-level entry points. `make test` is what CI runs (.ci/run).
SHELL := /bin/bash
BUILD_DIR ?= build
BUILD_TYPE ?= Release
JOBS ?= $(shell nproc)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup setup-system venv build zenohd test test-engine test-python bench demo clean

setup: setup-system venv

setup-system:
	bash scripts/setup-system.sh

# Python environment from the lockfile, plus the project's own packages (editable, no
# dependencies of their own beyond the lockfile); re-made when either changes.
LOCAL_PKGS := $(wildcard proto/python/pyproject.toml service/pyproject.toml viewer/pyproject.toml client/pyproject.toml)
venv: $(VENV)/.stamp
$(VENV)/.stamp: requirements.lock $(LOCAL_PKGS) | setup-system
	python3 -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.lock
	for p in $(dir $(LOCAL_PKGS)); do $(PY) -m pip install -q --no-deps --no-build-isolation -e $$p || exit 1; done
	touch $@

build: setup-system
	cmake -S engine -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=$(BUILD_TYPE)
	cmake --build $(BUILD_DIR) -j $(JOBS)

# The Zenoh router of several-host labs (tests/multihost): the official zenohd of the
# engine's zenoh release, built from engine/transport's Cargo.lock into the same target
# dir, so it shares the engine's zenoh build (engine/transport/Cargo.toml says how).
ZENOHD := $(BUILD_DIR)/transport/cargo/release/zenohd
zenohd: build
	PATH="$$HOME/.cargo/bin:$$PATH" cargo build --release --locked --quiet -p zenohd -j $(JOBS) \
	  --manifest-path engine/transport/Cargo.toml --target-dir $(abspath $(BUILD_DIR))/transport/cargo

# OMP_WAIT_POLICY=PASSIVE: the suites run several engines at once (ctest -j, a service's
# workers), more OpenMP threads than cores; libgomp's default spinning at each barrier
# then holds a core the awaited thread needs, and a 1 s engine run took 13-54 s (the
# branch tests: 155 s in all against 19 s passive; the whole ctest 68 s).
test-engine: build
	cd $(BUILD_DIR) && OMP_WAIT_POLICY=PASSIVE ctest --output-on-failure -j $(JOBS)

# The binaries are required here (not skipped): a test that cannot find them fails.
test-python: build venv zenohd
	FRAZIL_ENGINE_BIN=$(abspath $(BUILD_DIR))/bin/frazil-engine \
	FRAZIL_ZENOHD_BIN=$(abspath $(ZENOHD)) \
	FRAZIL_LOOPBACK_BIN=$(abspath $(BUILD_DIR))/bin/frazil-zenoh-loopback \
	OMP_WAIT_POLICY=PASSIVE \
	$(PY) -m pytest -q --durations=30 --timeout=300 tests

# The lockfile's downloads and installs (minutes, mostly waiting on the network) go on
# while the engine and its Zenoh crate compile; then the two test suites, one after the
# other.
test:
	$(MAKE) -j 2 build venv
	$(MAKE) test-engine test-python

# The paper's study on the embedded stack (demo/run_demo.py); SIZE=tiny|reduced|paper.
SIZE ?= reduced
demo: build venv
	$(PY) demo/run_demo.py --size $(SIZE) --out demo-output

bench: build
	$(BUILD_DIR)/bin/frazil-engine bench --bandwidth $(BENCH_ARGS)

clean:
	rm -rf $(BUILD_DIR)
