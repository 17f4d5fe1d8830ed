# Set-up and entry points. `make repro` and `make test` each create .venv from the lock first.
SHELL  := /bin/bash
.SHELLFLAGS := -o pipefail -ec
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-$(shell cat requirements.lock pyproject.toml | sha1sum | cut -c1-12)
export PATH := $(CURDIR)/$(BIN):$(PATH)
export MLFLOW_DISABLE_TELEMETRY := true

.PHONY: venv repro calibrate-study table2-study table3-study test test-fast test-all lint ui dashboard browser bench lab-up lab-down clean-venv

venv: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 needed, found " + sys.version' 
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# torch first, alone: the CPU wheel; a later range could otherwise pull a CUDA build
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-compile $$(grep '^torch==' requirements.lock) 2>&1 | { grep -v 'is ignored' || true; }
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-compile -r requirements.lock 2>&1 | { grep -v 'is ignored' || true; }
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps -e . 2>&1 | { grep -v 'is ignored' || true; }
	# the bytecode pip would write one file after another, on every core (184 s -> 140 s here);
	# files that are no Python 3.11 (templates, tests of other versions) fail as they do in pip
	$(BIN)/python -m compileall -q -j 0 $(VENV)/lib > /dev/null || true
	$(BIN)/python -m pip check
	rm -f $(VENV)/.installed-*
	touch $@

## the main job: the whole DVC pipeline on the embedded default data
repro: $(STAMP)
	dvc repro

## Table 2's kernel study: MI on positions and on displacements, STGCNN, STGCNN-L, 3 seeds
STUDY_SEEDS ?= 0,1,2
table2-study: $(STAMP)
	dvc exp run -S 'grids.kernels="mi,mi_displacement,l2,l"' \
	  -S 'grids.models="stgcnn,stgcnn_l,stgcnn_mi,stgcnn_mi_disp"' -S 'grids.train_seeds="$(STUDY_SEEDS)"' evaluate

## the calibration's recovery study: 40 trials per step (the default's 8 find the truth by luck);
## the studies resume, so it adds 32 trials to each of the default's
CALIBRATION_TRIALS ?= 40
calibrate-study: $(STAMP)
	dvc exp run -S 'grids.calibration_trials=$(CALIBRATION_TRIALS)' calibrate

## Table 3's study: the closed loop at the seeds the pilot sized for 80 % power (README
## "Table 3"); cells already computed are not rerun, so an interrupted study resumes
TABLE3_SEEDS ?= 1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16
table3-study: $(STAMP)
	dvc exp run -S 'grids.eval_seeds="$(TABLE3_SEEDS)"' table3

## fast tests (default CI run), the real-browser checks of the MLflow UI and the report included
test: $(STAMP) browser lint
	$(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder

## ruff: the lint rules and the format of pyproject.toml (`ruff format` fixes the format)
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

## the unit tests alone (no SUMO, stage, process or browser: tests/conftest.py marks those), ~1 min
test-fast: $(STAMP) lint
	$(BIN)/python -m pytest -m 'not slow and not integration'

## all tests, the slow ones included
test-all: $(STAMP) browser
	$(BIN)/python -m pytest -m ''

## MLflow UI over the project's store on 127.0.0.1:$(UI_PORT) (one worker: it starts in seconds)
UI_PORT ?= 5000
UI_STORE ?= $(CURDIR)/mlruns
ui: $(STAMP)
	mkdir -p $(UI_STORE)
	@echo "MLflow UI: http://127.0.0.1:$(UI_PORT) (opens on the Model training view; the store may be moved: artifact paths are relative to it)"
	$(BIN)/mlflow ui --backend-store-uri sqlite:///$(UI_STORE)/mlflow.db \
	  --default-artifact-root lcew-store:/artifacts --app-name lcew --host 127.0.0.1 --port $(UI_PORT) --workers 1

## Debian's Chromium for the browser tests (Playwright drives it; its own download cannot reach its host)
browser:
	@test -x /usr/bin/chromium || { echo "installing Debian's chromium (apt-get)"; \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null || \
	  { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null; }; }

## the Optuna study of `lcew-tune` on 127.0.0.1:8080 (DASHBOARD_PORT=...)
DASHBOARD_PORT ?= 8080
DASHBOARD_STORAGE ?= sqlite:///$(CURDIR)/optuna/studies.db
dashboard: $(STAMP)
	$(BIN)/optuna-dashboard $(DASHBOARD_STORAGE) --host 127.0.0.1 --port $(DASHBOARD_PORT)

## a lab on this machine (README "On a cluster"): PostgreSQL, mlflow server, a Ray head, loopback only (root)
lab-up: $(STAMP)
	$(BIN)/python -m lcew.lab up

lab-down: $(STAMP)
	$(BIN)/python -m lcew.lab down

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean-venv:
	rm -rf $(VENV)
