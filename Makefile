# labarm: the whole set-up is `make demo` (the main job) and `make test` (the suite).
# Both create or refresh the virtual environment in .venv from the pinned requirements.lock.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.labarm-installed
# the Python versions requirements.lock installs on (checked from a fresh clone: docs/setup.md)
PY_OK  := import sys; v = sys.version_info[:2]; sys.exit(0 if (3, 11) <= v <= (3, 13) else \
          f"labarm: Python {v[0]}.{v[1]} ({sys.executable}) cannot install requirements.lock: it needs Python 3.11, 3.12 or 3.13; run make with PYTHON=python3.11 (or 3.12, 3.13)")

.PHONY: demo test bench lock env clean mutate

$(STAMP): pyproject.toml requirements.lock
	@$(PYTHON) -c '$(PY_OK)'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

env: $(STAMP)

# `make demo` again replaces the previous ./labarm-demo/ (--force); `labarm demo` alone refuses to
demo: $(STAMP)
	$(VENV)/bin/labarm demo --force $(ARGS)

test: $(STAMP)
	$(PY) -m pytest -n 2 -q

# every benchmark, then one table of ratios against the anchors (ARGS=--full for the docs' sizes)
bench: $(STAMP)
	$(VENV)/bin/labarm bench all $(ARGS)

# mutation testing of the core with mutmut, module by module, outside `make test` (docs/testing.md);
# MODULES from `$(PY) tests/mutate.py --list` (default lie metrics trajectory), ARGS=--max-children 2
mutate: $(STAMP)
	$(PY) tests/mutate.py $(MODULES) $(ARGS)

# regenerate requirements.lock from pyproject.toml (ARGS=--upgrade to move every pin)
lock:
	@$(PYTHON) -c '$(PY_OK)'
	$(PYTHON) tools/lock.py $(ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
