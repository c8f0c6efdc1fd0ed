# Two set-up-to-result commands for a fresh machine: `make demo` and `make test`.
# Both build .venv from the lock when it is missing or the lock changed (ROS 2 Jazzy
# from the ros-jazzy-* wheels) and are quick when it is there.
#
#   make generate     rewrite what is generated from the code (fields, parameter tables, synopsis)
#   make lock         re-resolve requirements/*.in to the newest versions, on purpose
#   make test-kilted  the ROS tests again on ROS 2 Kilted (.venv-kilted); .ci/run runs both

PYTHON ?= python3
VENV   := .venv
KILTED := .venv-kilted

# Every ROS process started from here keeps DDS on loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# Bytecode is written as modules are first imported (the venv is filled without it:
# compiling all of it at install costs 30 s, most of it for modules no test imports).
unexport PYTHONDONTWRITEBYTECODE

# The locks are for CPython 3.11 on x86_64 Linux (manylinux_2_28), the machines this
# package is tested on; uv records the hash of every file of each pinned release.
LOCK_FLAGS := --quiet --generate-hashes --python-version 3.11 --python-platform x86_64-manylinux_2_28

.PHONY: demo test test-kilted lock bench clean-venv generate

# The suite on pytest-xdist's workers, each in a mount namespace of its own with a
# private /dev/shm (test/tools/isolated-python: Fast DDS's files of one worker's tests
# must not meet the other's checks, nor another ROS workload's on this machine), where
# this machine lets us make one; else in this process. Three workers on these 2-core
# machines: the ROS tests spend much of their time waiting on their nodes, so two left
# the cores idle (2026-12-22, quiet, back to back: pytest 381 s with two workers, 300 s
# with three, which used 177 % of a core); `make test WORKERS=1` for one.
WORKERS ?= 3
WORKER  := $(CURDIR)/test/tools/isolated-python
ISOLATED := $(shell PRECISION_STAGE_WORKER_PYTHON=true $(WORKER) 2>/dev/null && echo yes)
PARALLEL := $(if $(ISOLATED),--dist loadfile --tx $(WORKERS)*popen//python=$(WORKER))

# $(1): the venv; $(2): its lock. pip installs only the pinned uv (by hash); uv then
# makes the venv exactly the lock (removing what it does not list) and adds this
# package, editable, without its dependencies (they are the lock's).
define fill_venv
	@test -x $(1)/bin/python || $(PYTHON) -m venv $(1)
	$(1)/bin/python -m pip install --quiet --disable-pip-version-check --require-hashes --no-deps -r requirements/bootstrap.lock
	$(1)/bin/uv pip sync --quiet --python $(1)/bin/python --require-hashes $(2)
	$(1)/bin/uv pip install --quiet --python $(1)/bin/python --no-deps --no-build-isolation -e .
	@touch $@
endef

# Foxglove's own npm client, for the live view's test (test/ros/test_viewer.py): the
# versions and hashes of package-lock.json, as npm ci installs them.
FOXGLOVE_CLIENT := test/tools/foxglove

$(FOXGLOVE_CLIENT)/node_modules/.installed: $(FOXGLOVE_CLIENT)/package-lock.json
	npm ci --prefix $(FOXGLOVE_CLIENT) --no-audit --no-fund --silent
	@touch $@

$(VENV)/.installed: requirements/bootstrap.lock requirements/jazzy.lock setup.py
	$(call fill_venv,$(VENV),requirements/jazzy.lock)

$(KILTED)/.installed: requirements/bootstrap.lock requirements/kilted.lock setup.py
	$(call fill_venv,$(KILTED),requirements/kilted.lock)

demo: $(VENV)/.installed
	$(VENV)/bin/precision-stage benchmark

test: $(VENV)/.installed $(FOXGLOVE_CLIENT)/node_modules/.installed
	$(VENV)/bin/python -m mypy
	$(VENV)/bin/python -m ruff check precision_stage_ros test benchmarks
	$(VENV)/bin/python -m ruff format --check precision_stage_ros test benchmarks
	PRECISION_STAGE_REQUIRE_ROS=1 PRECISION_STAGE_WORKER_PYTHON=$(CURDIR)/$(VENV)/bin/python \
		$(VENV)/bin/python -m pytest --durations=25 $(PARALLEL)

test-kilted: $(KILTED)/.installed $(FOXGLOVE_CLIENT)/node_modules/.installed
	PRECISION_STAGE_REQUIRE_ROS=1 PRECISION_STAGE_WORKER_PYTHON=$(CURDIR)/$(KILTED)/bin/python \
		$(KILTED)/bin/python -m pytest -m "ros or rclpy" $(PARALLEL)

# What is generated from the code: params/fields.py and docs/parameters.md's tables (from the
# schema), the command synopsis in README.md and docs/cli.md (from the parsers).
generate: $(VENV)/.installed
	$(VENV)/bin/python -m precision_stage_ros.params.generate docs/parameters.md
	$(VENV)/bin/python -c "import pathlib; from precision_stage_ros.app.cli import write_synopsis; \
		[p.write_text(write_synopsis(p.read_text())) for p in map(pathlib.Path, ('README.md', 'docs/cli.md'))]"

# Upgrading is a decision: this re-resolves every input to its newest release; the code
# is fixed in the same change until `make test` passes again.
lock: $(VENV)/.installed
	$(VENV)/bin/uv pip compile $(LOCK_FLAGS) --upgrade requirements/bootstrap.in -o requirements/bootstrap.lock
	$(VENV)/bin/uv pip compile $(LOCK_FLAGS) --upgrade -c requirements/bootstrap.lock requirements/dev.in requirements/ros-jazzy.in -o requirements/jazzy.lock
	$(VENV)/bin/uv pip compile $(LOCK_FLAGS) --upgrade -c requirements/bootstrap.lock requirements/dev.in requirements/ros-kilted.in -o requirements/kilted.lock

bench: $(VENV)/.installed
	$(VENV)/bin/python benchmarks/bench_simulate.py
	$(VENV)/bin/python benchmarks/bench_analyze.py

clean-venv:
	rm -rf $(VENV) $(KILTED)
