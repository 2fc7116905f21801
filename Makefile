# Two commands on a fresh clone (Python 3.11+ and pip only):
#   make demo   - create .venv on first use, run the whole feeding demo, write runs/<time>/run.mcap
#   make test   - create .venv on first use, run the test suite
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test venv lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; sys.exit("Python 3.11+ is needed, found " + sys.version.split()[0]) if sys.version_info < (3, 11) else None'
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	@# The install leaves ~1 GB of dirty pages; written back during the first real-time run, that
	@# stalls the services past the safety monitor's 100 ms staleness limit. Flush it now.
	sync
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/feeding demo $(ARGS)

# Without ARGS, two runs (tests/conftest.py says which test goes where). First, side by side on every core: the
# unit tests, the integration tests that start no sim and those whose stack runs in lockstep (xdist group
# "lockstep": one stack at a time). Then the tests marked real_time in tests/conftest.py (wall-clock figures, or a
# stack at real time), one at a time with the machine to themselves. Each pytest run fails on collecting nothing
# (exit 5).
test: $(STAMP)
ifeq ($(strip $(ARGS)),)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest -n auto --dist loadgroup --durations=10 -m "not real_time"
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest --durations=15 -m real_time
else
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest $(ARGS)
endif

lint: $(STAMP)
	$(VENV)/bin/ruff check common services tools tests bench
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(VENV)/bin/python bench/ratios.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
