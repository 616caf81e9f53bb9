# safeteleop — the two commands of the README, plus lint and benchmarks.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEV    := $(VENV)/.installed-dev
DOCS   := $(VENV)/.installed-docs
#: The unit tier: every test that starts no ROS, no DDS peer, no browser and runs quickly.
FAST   := not ros and not ros2 and not browser and not slow

.PHONY: demo test test-fast lint docs bench stops clean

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

## make test: install the test extras and run the whole suite, in two tiers: the tests
## that do not race the clock on every core (pytest-xdist, a file per worker), then the
## realtime ones (ROS, DDS, browser, the live loop, signals) one at a time. Both tiers
## run; it fails if either does.
test: $(DEV)
	status=0; \
	$(BIN)/python -m pytest -m "not realtime" -n auto --dist loadfile || status=$$?; \
	$(BIN)/python -m pytest -m realtime || status=$$?; \
	exit $$status

## make test-fast: the unit tier only (no ROS, DDS, browser or long runs).
test-fast: $(DEV)
	$(BIN)/python -m pytest -m "$(FAST)"

## make lint: the pre-commit hooks on every file (ruff: style, imports, docstrings and the
## format), then mypy on the package.
lint: $(DEV)
	$(BIN)/pre-commit run --all-files --show-diff-on-failure
	$(BIN)/mypy

$(DOCS): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $(DOCS)

## make docs: the documentation site (MkDocs), warnings as errors, into site/.
docs: $(DOCS)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

## make stops: ros launch, ros2 launch and fly stopped at 50 random moments each (the
## suite stops each 12 times); the figures in tests/artifacts/stops.json.
stops: $(DEV)
	SAFETELEOP_STOPS=50 $(BIN)/python -m pytest -p no:cacheprovider tests/apps/test_stops.py

## make bench: benchmarks, results in benchmarks/results/.
## The batch simulator is also flown by BENCH_BASELINE, side by side (empty: not);
## 6e93528 is the main before the batch kernel's vectorised and subnormal-free rewrite.
BENCH_BASELINE ?= 6e93528
## Start-up is timed beside STARTUP_BASELINE too: c1efa68 is the main before the lazy start.
STARTUP_BASELINE ?= c1efa68
## The multi-obstacle QP beside QP_BASELINE: 758d6b9 is the main before the compiled QP.
QP_BASELINE ?= 758d6b9
bench: $(DEV)
	$(BIN)/python benchmarks/startup_bench.py $(if $(STARTUP_BASELINE),--baseline $(STARTUP_BASELINE))
	$(BIN)/python benchmarks/haptic_step_bench.py
	$(BIN)/python benchmarks/qp_bench.py $(if $(QP_BASELINE),--baseline $(QP_BASELINE))
	$(BIN)/python benchmarks/mujoco_bench.py
	$(BIN)/python benchmarks/batch_bench.py $(if $(BENCH_BASELINE),--baseline $(BENCH_BASELINE))
	$(BIN)/python benchmarks/live_bench.py
	$(BIN)/python benchmarks/ros_bench.py

clean:
	rm -rf $(VENV) build site src/*.egg-info .pytest_cache .hypothesis .mypy_cache .ruff_cache
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
