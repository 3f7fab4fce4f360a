# stratagem: the project's front door. Everything runs in a local virtual
# environment (.venv) that `make install` creates from pyproject.toml, so these
# targets work on a fresh machine with only python3 (3.11+) and make.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DEMO_DIR ?= runs/demo-dectiger

.PHONY: help install demo test test-slow bench lint clean distclean

help:
	@echo "make install    create $(VENV) and install stratagem with all extras (editable)"
	@echo "make demo       solve Dec-Tiger with G-DICE and print the result"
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

demo: install
	rm -rf $(DEMO_DIR)
	$(BIN)/stratagem solve dectiger --nodes 5 --discount 0.9 --horizon 100 --iterations 100 \
		--samples 100 --elites 5 --episodes 200 --crn --seed 0 --out $(DEMO_DIR)
	$(BIN)/stratagem evaluate dectiger $(DEMO_DIR)/controller.json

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
