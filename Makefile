# Kinect Retarget: set-up, tests, demo, build and benchmarks. `make help` lists the targets.
PYTHON ?= python3
VENV45 := .venv/bpy45
VENV50 := .venv/bpy50
PY45 := $(VENV45)/bin/python
PY50 := $(VENV50)/bin/python
PYTEST_FLAGS ?= -q -p no:cacheprovider
BLENDER ?= blender

.PHONY: help setup test test-core test-blender45 test-blender5 demo build install bench eval fixtures clean

help:
	@echo "make setup          virtual environments with bpy 4.5 LTS and bpy 5.0.1 (pinned)"
	@echo "make test           core tests once, bpy tests on both Blender versions"
	@echo "make demo           bundled takes onto the bundled character, headless -> out/"
	@echo "make build          extension zips per platform -> dist/"
	@echo "make install        install the linux/mac/windows zip into BLENDER=/path/to/blender"
	@echo "make bench          benchmarks -> out/bench.json and docs/BENCHMARKS.md"
	@echo "make eval           turning-filter and ablation evaluation -> out/eval/"

setup: $(VENV45)/.ready $(VENV50)/.ready

$(VENV45)/.ready: requirements/bpy45.txt requirements/common.txt
	$(PYTHON) -m venv $(VENV45)
	$(PY45) -m pip install -q -r requirements/bpy45.txt
	touch $@

$(VENV50)/.ready: requirements/bpy50.txt requirements/common.txt
	$(PYTHON) -m venv $(VENV50)
	$(PY50) -m pip install -q -r requirements/bpy50.txt
	touch $@

# The three suites run at once (most of their time is spent waiting on subprocesses, sockets and Blender
# start-ups); each prints its output when it ends, and `make test` fails if any of them fails.
test: setup
	@echo "core, bpy 4.5 and bpy 5.0 suites running in parallel; each prints when it ends"
	$(MAKE) --no-print-directory -j3 --output-sync=target test-core test-blender45 test-blender5

# Core tests run in a plain interpreter: bpy is installed in the venv but never imported by them.
test-core: $(VENV45)/.ready
	$(PY45) -m pytest $(PYTEST_FLAGS) tests/core

test-blender45: $(VENV45)/.ready
	$(PY45) -m pytest $(PYTEST_FLAGS) tests/blender

test-blender5: $(VENV50)/.ready
	$(PY50) -m pytest $(PYTEST_FLAGS) tests/blender

fixtures: $(VENV45)/.ready
	$(PY45) test_blend/make_fixtures.py

demo: $(VENV45)/.ready
	$(PY45) -m kinect_retarget demo --out out

eval: $(VENV45)/.ready
	$(PY45) -m kinect_retarget eval all --out out/eval

bench: setup
	$(PY45) -m kinect_retarget bench --out out/bench.json --table docs/BENCHMARKS.md

build: $(VENV50)/.ready
	$(PY50) tools/build_extension.py --dist dist

install: build
	$(PY50) tools/build_extension.py --dist dist --install "$(BLENDER)"

clean:
	rm -rf out dist build .pytest_cache
