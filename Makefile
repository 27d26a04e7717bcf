# Two entry points (see README): `make train` and `make test`. Each creates .venv with the pinned set.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
ARGS   ?=
# The main job: a short FOCOPS training on CPU; a fresh run folder each time (an existing one needs --resume).
TRAIN_ARGS ?= --env hopper-speed --total-samples 102400 --out runs/demo-$(shell date +%Y%m%d-%H%M%S)

.PHONY: train test setup clean

$(VENV)/.installed: requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.lock
	$(PY) -m pip install -q --no-deps -e .
	touch $@

setup: $(VENV)/.installed

train: setup
	$(VENV)/bin/focops train $(TRAIN_ARGS) $(ARGS)

# Two workers, each test file on one worker (module fixtures compile once): most of the suite is XLA
# compiles, which use one core each.
test: setup
	$(PY) -m pytest -n 2 --dist loadfile $(ARGS)

clean:
	rm -rf $(VENV)
