# nnftsmc_ros: `make demo` runs the main job, `make test` runs the tests.
# Both set up a Python 3.11 virtual environment with pinned dependencies and build the
# package with colcon first; `make setup` alone does that (a second call does almost nothing).

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SOURCES := $(shell find nnftsmc_ros config checkpoints -type f \( -name '*.py' -o -name '*.yaml' -o -name '*.npz' -o -name '*.pt' \) 2>/dev/null) setup.py setup.cfg package.xml
BUILT := install/nnftsmc_ros/share/nnftsmc_ros/package.xml
# Each run of the tests or the demo talks only to itself (see ../shared/notes/ros_on_pypi.md).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= $(shell echo $$(( $$$$ % 100 + 100 )))
export PYTHONUNBUFFERED := 1

.PHONY: setup build test test-unit shell demo benchmark clean

setup: $(BUILT)

$(STAMP): requirements.txt requirements-test.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --disable-pip-version-check -q -r requirements.txt -r requirements-test.txt
	touch $(STAMP)

$(BUILT): $(STAMP) $(SOURCES)
	$(BIN)/colcon build --base-paths . --event-handlers console_cohesion- summary-
	touch $(BUILT)

build: $(BUILT)

# pytest-xdist runs the tests on PYTEST_WORKERS processes (0: one process; one per core of
# the 2-core CI machine: three gave the same wall in a whole idle run, doc/test_suite.md,
# session 15), a test module
# per worker at a time (--dist loadfile: a module's fixtures are made once), the longest
# modules first (test/conftest.py: LONG_MODULES; xdist's reordering by test count is off);
# each worker talks DDS on a domain id of its own.
# The network tier (fleets of processes in network namespaces, bounded by wall-clock
# timeouts) runs after, alone on the machine, its JUnit file in build/network_tests, on
# NETWORK_WORKERS processes (0: one; 2 failed a 120 s bound at load 7: doc/test_suite.md);
# colcon test-result reads both (doc/test_suite.md).
PYTEST_WORKERS ?= 2
PYTEST_PARALLEL = -n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder
NETWORK_WORKERS ?= 0
NETWORK_TESTS = $(shell grep -l '^pytestmark = pytest.mark.network' test/test_*.py)

test: $(BUILT)
	rm -rf build/nnftsmc_ros/pytest_cache build/network_tests log/latest_test
	$(BIN)/colcon test --base-paths . --event-handlers console_direct+ \
	    --pytest-args -p no:cacheprovider $(PYTEST_PARALLEL) -m 'not network'
	$(BIN)/colcon test --base-paths . --event-handlers console_direct+ \
	    --test-result-base build/network_tests \
	    --pytest-args -p no:cacheprovider -n $(NETWORK_WORKERS) --dist loadfile \
	    --no-loadscope-reorder -m network $(NETWORK_TESTS)
	$(BIN)/colcon test-result --verbose

# The unit tier alone (plain pytest, no rclpy, no processes; test/conftest.py checks it):
# only the modules marked unit are collected, so no ROS module is even imported.  The
# linters (make test runs them) are left out: the rest is 780 tests (2026-12-24; 457 and 91 s of CPU on 2026-12-16).
UNIT_TESTS = $(shell grep -l '^pytestmark = pytest.mark.unit' test/test_*.py)
test-unit: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider $(PYTEST_PARALLEL) \
	    -m 'unit and not ros and not processes and not linter' $(UNIT_TESTS)

# An interactive shell with every executable on PATH (nnftsmc, bringup, arm_sim, ...):
# the venv, install/setup.bash and install/nnftsmc_ros/lib/nnftsmc_ros (setup.sh).  The
# domain id this Makefile chose for its own runs is dropped: the shell uses yours (or 0).
shell: $(BUILT)
	@echo 'nnftsmc_ros shell: `nnftsmc --help`; exit or Ctrl-D to leave'
	@$(if $(filter environment,$(origin ROS_DOMAIN_ID)),,env -u ROS_DOMAIN_ID) \
	    NNFTSMC_SHELL=1 bash --rcfile setup.sh -i

demo: $(BUILT)
	$(BIN)/python -m nnftsmc_ros.tools.demo

benchmark: $(BUILT)
	$(BIN)/python -m nnftsmc_ros.tools.benchmark --output runs/benchmark

clean:
	rm -rf build install log
