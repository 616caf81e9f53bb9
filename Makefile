# safeteleop — the two commands of the README, plus lint and benchmarks.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEV    := $(VENV)/.installed-dev

.PHONY: demo test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# The extras every README command needs: the live page, MP4 video, sweeps on a Dask cluster.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[live,video,sweep]"
	touch $(STAMP)

$(DEV): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,lint,bench,ros2]"
	touch $(DEV)

## make demo: create the virtual environment, install, run the main job.
demo: $(STAMP)
	$(BIN)/safeteleop reproduce --out out/reproduce

## make test: install the test extras and run the whole suite.
test: $(DEV)
	$(BIN)/python -m pytest

## make lint: ruff (style, imports, docstrings) and mypy on the package.
lint: $(DEV)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

## make bench: benchmarks, results in benchmarks/results/.
## The batch simulator is also flown by BENCH_BASELINE, side by side (empty: not);
## 6e93528 is the main before the batch kernel's vectorised and subnormal-free rewrite.
BENCH_BASELINE ?= 6e93528
bench: $(DEV)
	$(BIN)/python benchmarks/haptic_step_bench.py
	$(BIN)/python benchmarks/mujoco_bench.py
	$(BIN)/python benchmarks/batch_bench.py $(if $(BENCH_BASELINE),--baseline $(BENCH_BASELINE))
	$(BIN)/python benchmarks/live_bench.py
	$(BIN)/python benchmarks/ros_bench.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .hypothesis .mypy_cache .ruff_cache
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
