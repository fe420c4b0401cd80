# EITS head-posture toolkit. `make help` lists the targets.
SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
KERNEL := eits
PATIENT ?= demo
SENSOR ?= 5963777
# ids and settings reach the shell through the environment ("$$PATIENT"), never pasted
# into a command line; SET="drift_model=nmni stationary.outlier_dps=0.05" gives each as --set
SET ?=
export PATIENT SENSOR SET
SETS := set -f; sets=(); for s in $$SET; do sets+=(--set "$$s"); done

.DEFAULT_GOAL := help
.PHONY: help setup test lint lab clean lock bench bench-parts bench-clinical bench-memory \
  demo-data calibration \
  report reports \
  study demo-study demo-days

help: ## List the targets
	@grep -E '^[a-zA-Z_-]+:.*?## ' $(MAKEFILE_LIST) | \
	  awk 'BEGIN {FS = ":.*?## "}; {printf "  \033[36m%-14s\033[0m %s\n", $$1, $$2}'

$(STAMP): requirements.lock pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "eits needs Python >= 3.11"'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python (eits)" >/dev/null
	touch $(STAMP)

setup: $(STAMP) ## Create .venv from the lock file and register the Jupyter kernel "eits"

test: $(STAMP) ## Run the test suite
	$(PY) -m pytest -q

lint: $(STAMP) ## Lint with ruff
	$(VENV)/bin/ruff check eits tests benchmarks notebooks

lab: $(STAMP) ## Jupyter Lab on the eits kernel (the .py notebooks open as notebooks)
	JUPYTER_CONFIG_PATH=$(CURDIR)/.jupyter $(VENV)/bin/jupyter lab --notebook-dir=notebooks

lock: $(STAMP) ## Re-pin requirements.lock from the current environment
	{ echo '# Exact pins for the eits environment (pip freeze of a working .venv, Python 3.11).'; \
	  echo '# Regenerate: make lock'; $(PY) -m pip freeze --exclude-editable | grep -v '^eits'; } > requirements.lock

bench: $(STAMP) ## Speed and accuracy side by side: writes benchmarks/results.json and RESULTS.md
	$(PY) benchmarks/bench.py

bench-clinical: $(STAMP) ## A living head told and found (3 seeds, every case, the demo study), 5-day patients: RESULTS.md
	$(PY) benchmarks/bench_clinical.py --study 20 --multi-day 5

bench-parts: $(STAMP) demo-data data/sensors/5963777.toml ## The single benchmarks: reader, simulator, cube calibration, drift, memory
	$(PY) benchmarks/bench_read.py
	$(PY) benchmarks/bench_simulate.py
	$(PY) benchmarks/bench_calibration.py
	$(PY) benchmarks/bench_drift.py
	$(PY) benchmarks/bench_memory.py

bench-memory: $(STAMP) ## Peak memory of the whole process tree of `eits report PATIENT` (demo), from an empty cache: RESULTS.md
	@if [ "$$PATIENT" = "demo" ] && [ -z "$$EITS_REGISTRY" ]; then $(MAKE) --no-print-directory \
	  demo-data data/sensors/5963777.toml; fi
	@$(SETS); $(PY) benchmarks/bench_memory.py --report "$$PATIENT" "$${sets[@]}"


calibration: $(STAMP) ## Calibrate a sensor from its cube recording: make calibration SENSOR=<device id or .cwa>
	@if [ "$$SENSOR" = "5963777" ]; then $(MAKE) --no-print-directory demo-data; fi
	$(VENV)/bin/eits notebook 01_sensor_calibration -p sensor="$$SENSOR" -p save=True --force \
	  --out "reports/sensors/$$(basename "$${SENSOR%.cwa}").html"

report: $(STAMP) ## Patient report: make report PATIENT=<id> [SET="name=value ..."] writes reports/<id>/
	@if [ "$$PATIENT" = "demo" ]; then $(MAKE) --no-print-directory demo-data \
	  data/sensors/5963777.toml; fi
	@$(SETS); start=$$(date +%s); $(VENV)/bin/eits report "$$PATIENT" "$${sets[@]}" && \
	  echo "make report PATIENT=$$PATIENT: $$(( $$(date +%s) - start )) s"

data/sensors/5963777.toml: data/raw/demo_cube.cwa
	$(MAKE) --no-print-directory calibration SENSOR=5963777

reports: $(STAMP) ## Reports of every registered patient (parallel with make -j)
	$(MAKE) $(addprefix report-,$(shell $(VENV)/bin/eits patients 2>/dev/null))

report-%: $(STAMP)
	$(MAKE) --no-print-directory report PATIENT=$*

JOBS ?= 2
STUDY_N ?= 20
STUDY_DIR := data/demo-study
export JOBS

study: $(STAMP) ## Every registered patient's report (missing or stale only, JOBS at once) and reports/study/
	@if [ -z "$$EITS_REGISTRY" ]; then $(MAKE) --no-print-directory demo-data \
	  data/sensors/5963777.toml; fi
	@$(SETS); start=$$(date +%s); $(VENV)/bin/eits study --jobs "$$JOBS" "$${sets[@]}" && \
	  echo "make study: $$(( $$(date +%s) - start )) s"

demo-study: $(STUDY_DIR)/data/sensors/5963777.toml ## Simulate STUDY_N (20) 24 h patients and two 5-day ones in data/demo-study/ and calibrate their sensor

$(STUDY_DIR)/data/patients.toml: | $(STAMP)
	$(VENV)/bin/eits demo --study $(STUDY_N) --raw-dir $(STUDY_DIR)/data/raw --registry $@

$(STUDY_DIR)/data/sensors/5963777.toml: $(STUDY_DIR)/data/patients.toml
	EITS_REGISTRY=$< $(VENV)/bin/eits notebook 01_sensor_calibration -p sensor=5963777 --force \
	  -p save=True --out $(STUDY_DIR)/reports/sensors/5963777.html

DAYS ?= 5
DAYS_DIR := data/demo-days

demo-days: $(DAYS_DIR)/data/sensors/5963777.toml ## Simulate a DAYS (5) day patient at 100 Hz in data/demo-days/ (its registry, the regimen) and calibrate its sensor

$(DAYS_DIR)/data/patients.toml: | $(STAMP)
	$(VENV)/bin/eits demo --days $(DAYS) --raw-dir $(DAYS_DIR)/data/raw --registry $@

$(DAYS_DIR)/data/sensors/5963777.toml: $(DAYS_DIR)/data/patients.toml
	EITS_REGISTRY=$< $(VENV)/bin/eits notebook 01_sensor_calibration -p sensor=5963777 --force \
	  -p save=True --out $(DAYS_DIR)/reports/sensors/5963777.html

DEMO_FILES := data/raw/demo.cwa data/raw/demo_cube.cwa data/raw/demo_bench.cwa \
  data/raw/demo_bench2.cwa

demo-data: $(DEMO_FILES) ## Simulate the demo sensor's cube and bench recordings and the demo patient

$(DEMO_FILES) &: $(STAMP) $(wildcard eits/simulate/*.py)
	$(VENV)/bin/eits demo --raw-dir data/raw

clean: ## Remove the environment, caches and the reports the toolkit wrote (a person's files stay)
	@if [ -x $(VENV)/bin/eits ]; then $(VENV)/bin/eits clean; fi
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis benchmarks/out
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
