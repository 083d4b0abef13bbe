# Set-up and common tasks. `make run` and `make test` create .venv when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run test test-all bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e ".[test,bench]"
	touch $@

run: $(VENV)/.installed          ## the main job on the embedded default dataset
	$(BIN)/python -m pipeline +stage=all

test: $(VENV)/.installed         ## the fast test suite
	$(BIN)/python -m pytest -m "not slow" -q

test-all: $(VENV)/.installed     ## every test, slow ones included
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed        ## every benchmark (prints tables)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) outputs/runs outputs/multirun
