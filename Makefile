# Two set-up-to-result commands for a fresh machine: `make demo` and `make test`.
# Both build .venv when it is missing (ROS 2 Jazzy from the ros-jazzy-* wheels)
# and are quick when it is there.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.precision-stage-installed

# Every ROS process started from here keeps DDS on loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: demo test bench clean-venv

$(STAMP): requirements/dev.txt requirements/ros-wheels.txt setup.py
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements/dev.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	# Bytecode now, as pip does for a regular install: an editable install has none, and
	# with PYTHONDONTWRITEBYTECODE set every command would compile the package again.
	$(BIN)/python -m compileall -q precision_stage_ros
	@touch $@

demo: $(STAMP)
	$(BIN)/precision-stage benchmark

test: $(STAMP)
	$(BIN)/python -m mypy
	$(BIN)/python -m ruff check precision_stage_ros test benchmarks
	$(BIN)/python -m ruff format --check precision_stage_ros test benchmarks
	PRECISION_STAGE_REQUIRE_ROS=1 $(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_simulate.py
	$(BIN)/python benchmarks/bench_analyze.py

clean-venv:
	rm -rf $(VENV)
