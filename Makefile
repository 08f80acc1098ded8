# meshmark: two commands do everything on a fresh machine.
#   make demo   create .venv, install meshmark, run the paper pipeline on the built-in model
#   make test   create .venv, install meshmark with its test and training extras, run the tests
#               (the fast suite, then the fuzz targets at 10,000 examples each)
#   make bench  run every benchmark with quick settings (benchmarks/run_all.py; --full for README's)
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
PIP     = $(BIN)/python -m pip

.PHONY: demo test venv lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

$(VENV)/.demo-installed: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e .
	touch $@

$(VENV)/.test-installed: pyproject.toml tests/plugins_pkg/meshmark-example/pyproject.toml | $(BIN)/python
	$(PIP) install -q -e ".[test,train,distributed]"
	$(PIP) install -q -e tests/plugins_pkg/meshmark-example
	touch $@ $(VENV)/.demo-installed

venv: $(VENV)/.demo-installed

demo: $(VENV)/.demo-installed
	$(BIN)/meshmark run paper --out runs/demo
	@echo "report: runs/demo/report.md"

test: $(VENV)/.test-installed
	$(BIN)/python -m pytest -q -m "not fuzz"
	MESHMARK_FUZZ_EXAMPLES=10000 $(BIN)/python -m pytest -q -m fuzz

lint: $(VENV)/.test-installed
	$(BIN)/python -m ruff check .

bench: $(VENV)/.test-installed
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf runs .pytest_cache build *.egg-info
