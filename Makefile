# One command sets up and runs the main job; one sets up and runs every test (see README).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup train test test-fast wheel bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench,sweep,deploy]'
	touch $(STAMP)

setup: $(STAMP)

train: $(STAMP)  ## the main job: PER-MADDPG with the default (paper) config
	$(VENV)/bin/flock-train $(ARGS)

test: $(STAMP)  ## every test, unit and integration (what CI runs), one worker per core, one torch thread each
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist worksteal --durations=25

test-fast: $(STAMP)  ## unit tests only
	$(PY) -m pytest -q -m "not integration"

wheel: $(STAMP)  ## build/dist/flock_torchrl-*.whl: the package with conf/ and the pretrained policies inside
	rm -rf build
	$(PY) -m pip wheel --quiet --no-deps --no-build-isolation --no-index -w build/dist .

bench: $(STAMP)
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_replay.py
	$(PY) benchmarks/bench_maddpg_update.py
	$(PY) benchmarks/train_throughput.py

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache
