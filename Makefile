# The two commands of the README:
#   make run    create .venv, install everything, run the main job (plan a path on a built-in bowl)
#   make test   run the test suite (creates .venv first if needed)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# torch first, pinned: a bare `torch` requirement would pull a multi-GB CUDA build here.
TORCH_SPEC ?= torch==2.13.0
OUT ?= outputs/plan
export MPLBACKEND ?= Agg

.PHONY: setup run test test-all bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

run: setup
	$(PY) -m cpp_rl.plan out=$(OUT)

test: setup
	$(PY) -m pytest -n 2

test-all: setup
	$(PY) -m pytest -n 2 -m ""

bench: setup
	$(PY) -m benchmarks.calibration.geometry --json benchmarks/records/geometry.json

clean:
	rm -rf outputs multirun .pytest_cache
