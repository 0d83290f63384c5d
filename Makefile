# Quick start: `make run` (default scenario, writes out/run.rrd and out/summary.json), `make test`.
# The test environment has the ray, ompl, gym, rosbag and ros2 extras: CI runs a small sweep on a local Ray instance, plans
# with OMPL, checks the Gymnasium environment and reads back the ROS 2 bags runs write.
# `make run` needs the core alone (mujoco, numpy, OpenCV, Rerun, python-osc); `make test` adds the test extras.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(VENV)/.pip
CORE := $(VENV)/.core
STAMP := $(VENV)/.installed

.PHONY: install ros2 run test bench lint clean

# The venv and a current pip, which every other target builds on.
$(PIP):
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	touch $(PIP)

$(CORE): pyproject.toml $(PIP)
	$(BIN)/pip install --quiet -e .
	touch $(CORE)

# The test environment in one install (the core with it): one resolve, one editable build. ROS 2's tf2_msgs (for
# --ros2's /tf and /tf_static) has no wheel: it is built into the venv from its definition, with gcc (about 4 s).
$(STAMP): pyproject.toml $(PIP)
	$(BIN)/pip install --quiet -e ".[test,ray,ompl,gym,rosbag,ros2]"
	$(BIN)/python scripts/build_tf2_msgs.py
	touch $(STAMP) $(CORE)

install: $(STAMP)

# The live ROS 2 face alone (`diffbot run --ros2`): the ros2 extra and tf2_msgs built beside it.
ros2: $(CORE)
	$(BIN)/pip install --quiet -e ".[ros2]"
	$(BIN)/python scripts/build_tf2_msgs.py

run: $(CORE)
	$(BIN)/diffbot run paper --out out

# One worker per core; each test holds itself to its own processes and files, so the order does not matter.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal

# The benchmark compares against pyswarms and AprilTag 3 (pupil-apriltags), an optional extra.
bench: $(STAMP)
	$(BIN)/pip install --quiet -e ".[bench,rosbag]"
	$(BIN)/diffbot bench

# The formatter's check and the linter, as CI runs them before the tests: ruff alone, not the package.
lint: $(PIP)
	$(BIN)/pip install --quiet "ruff==0.17.8"
	$(BIN)/ruff format --check sim planner scripts tests
	$(BIN)/ruff check sim planner scripts tests

clean:
	rm -rf $(VENV) out
