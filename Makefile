# cbf_filter developer entry points.
#   make demo    run the demo in a local virtual environment (.venv)
#   make test    run the lint gate, then the test suite (TEST_WORKERS=2 processes; 0 = in one)
#   make lint    ruff (package, tests) and mypy (cbf_filter/core)
#   make bench   run the timing benchmark
#   make venv    create/refresh .venv only (a no-op when it is up to date)
#   make clean   remove build outputs (keeps .venv; `make distclean` removes it too)

VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
# Files whose change means the venv must be refreshed.
DEPS    := requirements.txt requirements-ray.txt setup.py setup.cfg package.xml
# What `make lint` checks with ruff (ruff.toml); mypy reads its files from mypy.ini.
LINTED  := cbf_filter test launch setup.py
# pytest-xdist workers of `make test` (each its own ROS domain: test/conftest.py);
# whole modules go to one worker, so that a module's shared process graph starts once.
TEST_WORKERS ?= 2

# ROS 2 settings for everything run from here: the Fast DDS middleware that
# requirements.txt installs, and discovery kept on this machine.
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export PIP_NO_INPUT := 1
# Bytecode is written where Python compiles it (the venv, __pycache__/): with
# PYTHONDONTWRITEBYTECODE set, as on this project's machines, every process the
# suite starts compiled rclpy, trimesh, scipy, ... again at import (filter_node's
# imports 2.2 -> 1.0 s; the two-worker part of `make test` 9:16 -> 6:41 when measured).
unexport PYTHONDONTWRITEBYTECODE
export PIP_DISABLE_PIP_VERSION_CHECK := 1

# What `make venv` installs, and the installer it uses for it (pip when it cannot).
REQS    := -r requirements.txt -r requirements-ray.txt
UV_PIN  := uv==0.13.8

# Interpreters tried, in order, for a new venv; PYTHON=... overrides.
PYTHON_CANDIDATES := python3.11 python3.12 python3.13 python3.10 python3

.PHONY: venv lint test demo bench clean distclean

venv: $(STAMP)

$(VPY):
	@set -e; py="$(PYTHON)"; \
	if [ -z "$$py" ]; then \
	  for c in $(PYTHON_CANDIDATES); do \
	    if command -v "$$c" >/dev/null 2>&1 && "$$c" -c 'import sys, venv, ensurepip; sys.exit(not ((3, 10) <= sys.version_info[:2] < (3, 14)))' >/dev/null 2>&1; then \
	      py="$$c"; break; \
	    fi; \
	  done; \
	fi; \
	if [ -z "$$py" ]; then \
	  echo "error: need Python >=3.10,<3.14 with the venv module (tried: $(PYTHON_CANDIDATES))" >&2; exit 1; \
	fi; \
	echo "creating $(VENV) with $$("$$py" -c 'import sys; print(sys.executable, sys.version.split()[0])')"; \
	"$$py" -m venv $(VENV)

$(STAMP): $(DEPS) | $(VPY)
	$(VPY) -m pip install --upgrade pip
	# The pinned requirements go in with uv (the same versions: 32-34 s with pip from a warm
	# cache, 10 s with uv from a cold one, 3.5 s warm; docs/development.md); with pip when uv
	# cannot (not installable here, or it fails). Neither byte-compiles at install: pip's
	# compile of every file (Ray's thousands) took a third of its install; what is imported
	# is compiled on first import instead (see PYTHONDONTWRITEBYTECODE above).
	{ $(VPY) -m pip install $(UV_PIN) && $(VENV)/bin/uv pip install --python $(VPY) $(REQS); } \
	  || { echo "uv could not install the requirements: installing them with pip" >&2; \
	       $(VPY) -m pip install --no-compile $(REQS); }
	$(VPY) -m pip install --no-deps --no-build-isolation -e .
	@touch $@

lint: venv
	$(VENV)/bin/ruff check $(LINTED)
	$(VENV)/bin/mypy

# Everything but the `loaded` tests runs on TEST_WORKERS processes, the ROS
# process graphs included (their waits are on conditions, bounded for a loaded
# machine); the `loaded` tests start busy processes on purpose beside a
# wall-clock loop, so they run afterwards alone, in one process: a second
# worker would add load beyond the condition they test (docs/development.md, Tests);
# so do the `alone` tests, which match a live run against another by their timing.
test: lint
	$(VPY) -m pytest -q --durations=15 -n $(TEST_WORKERS) --dist loadfile -m "not loaded and not alone" test
	$(VPY) -m pytest -q --durations=10 -m "loaded or alone" test

demo: venv
	$(VENV)/bin/cbf-filter demo

bench: venv
	$(VENV)/bin/cbf-filter bench --timing

clean:
	rm -rf build install log out .pytest_cache .hypothesis .mypy_cache .ruff_cache *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
