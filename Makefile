# Two commands on a fresh machine:
#   make demo   — bootstrap .venv, build the demo corpus, run the main job into runs/demo/
#   make test   — bootstrap .venv, run the test suite
#   make lab    — bootstrap .venv, open the notebooks in JupyterLab (pyvista's trame backend
#                 gives the interactive 3-D head views)
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# Extra pip arguments, e.g. PIP_ARGS="--extra-index-url https://download.pytorch.org/whl/cpu"
PIP_ARGS ?=
STAMP := $(VENV)/.bootstrapped
PYTEST_ARGS ?=
# the suite on every core (pytest-xdist); whole test files per worker (--dist loadfile), so a
# file's module fixtures run once; the shared demo run is built once for all workers
# (tests/conftest.py); the slowest files go first (conftest's SLOW_FIRST, kept by
# --no-loadscope-reorder). PYTEST_WORKERS=0 runs in one process.
PYTEST_WORKERS ?= auto

.PHONY: demo test lab bootstrap bench clean-venv

bootstrap: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt $(PIP_ARGS) -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(PY) -m analysis run --manifest demo --out runs/demo --archive-existing

test: $(STAMP)
	$(PY) -m pytest -n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)

# JupyterLab refuses to start as root without --allow-root (containers, lab machines); its root
# is the checkout, so both notebooks/ and the runs' executed notebooks (runs/<run>/notebooks/)
# are reachable; it opens on notebooks/.
LAB_ARGS ?= $(if $(filter 0,$(shell id -u)),--allow-root,)

lab: $(STAMP)
	$(PY) -c "from analysis.workflow.notebook_runner import ensure_kernel; ensure_kernel()"
	$(VENV)/bin/jupyter lab --ServerApp.root_dir="$(CURDIR)" --LabApp.default_url=/lab/tree/notebooks $(LAB_ARGS)

# Every timed bench, each at its defaults (bench/README.md has each one's figures and the flags of
# its issue's runs, e.g. bench_pipeline.py --scale). bench/bench_real_speech.py is not timed: it
# evaluates on ../shared/data's clips, run it by hand.
bench: $(STAMP)
	$(PY) bench/bench_prosody.py
	$(PY) bench/bench_hmm.py
	$(PY) bench/bench_estep.py
	$(PY) bench/bench_stage1.py
	$(PY) bench/bench_neural.py
	$(PY) bench/bench_pipeline.py
	$(PY) bench/bench_mlpg.py
	$(PY) bench/bench_render.py
	$(PY) bench/bench_tracking.py
	$(PY) bench/bench_abtest.py
	$(PY) bench/bench_sweep.py

clean-venv:
	rm -rf $(VENV)
