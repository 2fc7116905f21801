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

# Without ARGS, two runs. First the unit tests (pure logic, nothing timed) and the integration tests marked
# any_load (a stack in lockstep, or at full speed with nothing judged on the wall clock: a busy machine slows them
# but cannot fail them) side by side on every core; then the other integration tests one at a time with the
# machine to themselves (their stacks run at real time). Each pytest run fails on collecting nothing (exit 5).
test: $(STAMP)
ifeq ($(strip $(ARGS)),)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest -n auto --dist loadfile --durations=10 -m "not integration or any_load"
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/python -m pytest --durations=15 -m "integration and not any_load"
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
