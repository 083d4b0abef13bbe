# Set-up and common tasks. `make run` and `make test` create .venv when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

# The documentation site into site/; --strict: any warning (a broken link or anchor, a docstring
# mkdocstrings cannot read) fails. NO_MKDOCS_2_WARNING: mkdocs-material's banner about its successor.
DOCS_BUILD := NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict --quiet

.PHONY: run test lint test-all bench docs clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e ".[test,bench,docs]"
	touch $@

run: $(VENV)/.installed          ## the main job on the embedded default dataset
	$(BIN)/python -m pipeline +stage=all

test: $(VENV)/.installed         ## lint and types, the fast test suite, then the docs build (strict: a broken link fails)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -m "not slow" -q
	$(DOCS_BUILD)

lint: $(VENV)/.installed         ## ruff and mypy only (part of make test)
	$(BIN)/ruff check .
	$(BIN)/mypy

test-all: $(VENV)/.installed     ## every test, slow ones included
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed        ## every benchmark (prints tables, rewrites its section of benchmarks/README.md)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

docs: $(VENV)/.installed         ## the documentation site into site/ (mkdocs build --strict)
	$(DOCS_BUILD)

clean:
	rm -rf $(VENV) outputs/runs outputs/multirun site
