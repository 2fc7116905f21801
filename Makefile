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

# Without ARGS, two runs. First, side by side on every core: the unit tests (pure logic, nothing timed), the
# integration tests that start no stack (marker no_stack) and those whose stack runs in lockstep (marker
# beside_units; xdist group "lockstep": one after the other on one worker, since two lockstep stacks that met ran
# 3x slower, measured). Then the integration tests with a real-time stack, one at a time with the machine to
# themselves. Each pytest run fails on collecting nothing (exit 5).
test: $(STAMP)
ifeq ($(strip $(ARGS)),)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest -n auto --dist loadgroup --durations=10 -m "not integration or no_stack or beside_units"
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest --durations=15 -m "integration and not no_stack and not beside_units"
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
