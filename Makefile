# stratagem: the project's front door. Everything runs in a local virtual
# environment (.venv) that `make install` creates from pyproject.toml, so these
# targets work on a fresh machine with only python3 (3.11+) and make.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DEMO_DIR ?= runs/demo

.PHONY: help install demo test test-slow bench lint clean distclean

help:
	@echo "make install    create $(VENV) and install stratagem with all extras (editable)"
	@echo "make demo       the paper's experiments, quick version (< 2 min): prints where the report is"
	@echo "make test       the test suite (fast; slow tests excluded)"
	@echo "make test-slow  only the slow tests"
	@echo "make bench      the benchmarks (benchmarks/run_all.py)"
	@echo "make lint       ruff"
	@echo "make clean      remove caches and build output (keeps $(VENV) and runs/)"
	@echo "make distclean  clean, and remove $(VENV)"

install: $(STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstalls only when pyproject.toml changes (or the venv is new).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --disable-pip-version-check -e '.[all]'
	@touch $@

# Replaces $(DEMO_DIR) each time (stratagem itself never overwrites a run).
demo: install
	rm -rf $(DEMO_DIR)
	$(BIN)/stratagem reproduce --quick --out $(DEMO_DIR)
	@echo "demo report: $(DEMO_DIR)/report.md (tables, figures, replay and which of the paper's shapes held)"

test: install
	$(BIN)/python -m pytest -q

test-slow: install
	$(BIN)/python -m pytest -q -m slow

bench: install
	$(BIN)/python benchmarks/run_all.py

lint: install
	$(BIN)/ruff check .

clean:
	rm -rf build dist .pytest_cache .ruff_cache .hypothesis src/*.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -print -exec rm -rf {} +
	find . -path ./$(VENV) -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -print -exec rm -f {} +

distclean: clean
	rm -rf $(VENV)
