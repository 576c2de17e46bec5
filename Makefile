# Frazil: top-level entry points. `make test` is what CI runs (.ci/run).
SHELL := /bin/bash
BUILD_DIR ?= build
BUILD_TYPE ?= Release
JOBS ?= $(shell nproc)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup setup-system venv build test test-engine test-python bench clean

setup: setup-system venv

setup-system:
	bash scripts/setup-system.sh

# Python environment from the lockfile; re-created when the lockfile changes.
venv: $(VENV)/.stamp
$(VENV)/.stamp: requirements.lock
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.lock
	touch $@

build: setup-system
	cmake -S engine -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=$(BUILD_TYPE)
	cmake --build $(BUILD_DIR) -j $(JOBS)

test-engine: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

test-python: build venv
	$(PY) -m pytest -q tests

test: test-engine test-python

bench: build
	$(BUILD_DIR)/bin/frazil-engine bench

clean:
	rm -rf $(BUILD_DIR)
