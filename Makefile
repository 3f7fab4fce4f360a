# stratagem: the project's front door. Everything runs in a local virtual
# environment (.venv) that `make install` creates from pyproject.toml, so these
# targets work on a fresh machine with only python3 (3.11+) and make.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DEMO_DIR ?= runs/demo

.PHONY: help install demo test test-fast test-slow test-full fuzz mutate mutate-score bench lint clean distclean

help:
	@echo "make install    create $(VENV), install stratagem with all extras (editable), compile its kernels"
	@echo "make demo       the paper's experiments, quick version (30-40 s once compiled): prints where the report is"
	@echo "make test       the test suite (all but the long fuzz runs and the full reproduction)"
	@echo "make test-fast  the fast tests only (~1 min)"
	@echo "make fuzz       the long hypothesis fuzz runs (~3 min)"
	@echo "make test-slow  only the slow tests (the full reproduction included)"
	@echo "make test-full  the full reproduction's fitness and shape checks (~1 h on 2 cores)"
	@echo "make mutate     mutation testing of the core modules, one module at a time (~2 h 30 min on 2 cores)"
	@echo "                (MUTATE_MODULES=\"bounds executor\" for some of them; docs/testing.md)"
	@echo "make bench      the benchmarks (benchmarks/run_all.py)"
	@echo "make lint       ruff"
	@echo "make clean      remove caches and build output (keeps $(VENV) and runs/)"
	@echo "make distclean  clean, and remove $(VENV)"

install: $(STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstalls only when pyproject.toml changes (or the venv is new).
# Then compiles the simulation kernels once (stratagem/warm.py, about a minute on 2 cores),
# so that the first `make demo` on a new machine takes the 30-40 s of the later ones; if
# that fails the install still stands (the kernels then compile on first use).
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --disable-pip-version-check -e '.[all]'
	-env -u PYTHONPATH $(BIN)/python -m stratagem.warm
	@touch $@

# Replaces $(DEMO_DIR) each time (stratagem itself never overwrites a run).
demo: install
	rm -rf $(DEMO_DIR)
	$(BIN)/stratagem reproduce --quick --out $(DEMO_DIR)
	@echo "demo report: $(DEMO_DIR)/report.md (tables, figures, replay and which of the paper's shapes held)"

# The whole suite but the long fuzz runs and the full reproduction: the fast tests and
# the slow ones that fit (the docs' shell blocks, the longest command runs).
# `make test-fast` skips the slow ones; `make test-full` is the full reproduction at the
# default seed (its fitness thresholds and the paper's shapes), about an hour on 2 cores.
# -n auto: one pytest worker per core (pytest-xdist); --dist loadfile keeps each test file on
# one worker, so a file's shared fixtures are built once. Alone the suite used one core.
PYTEST_PARALLEL ?= -n auto --dist loadfile

test: install
	$(BIN)/python -m pytest -q $(PYTEST_PARALLEL) -m "not fuzz and not full"

test-full: install
	$(BIN)/python -m pytest -q -m full

test-fast: install
	$(BIN)/python -m pytest -q $(PYTEST_PARALLEL)

test-slow: install
	$(BIN)/python -m pytest -q -m slow

fuzz: install
	$(BIN)/python -m pytest -q -m fuzz

# Mutation testing (docs/testing.md): mutmut, configured in pyproject.toml [tool.mutmut],
# mutates one module at a time and runs only the selected fast tests that reach each
# mutated function. Not part of `make test`. MUTATE_JOBS caps the worker processes.
# Runs with the sources mutmut copies into mutants/ (PYTHONPATH must not point elsewhere).
MUTATE_MODULES ?= bounds adversary executor evaluation gdice controller domains.tabular engine.exact fusion training domains.dpomdp engine.simulate limits atomic runs.runlock search_space upper_bound domains.ctf.detection experiments.fitness polish \
	domains.python domains.python_sim domains.python_episode domains.python_pool domains.pool_guard \
	integrations.macro_pettingzoo domains.ctf.answers domains.ctf.measure
MUTATE_JOBS ?= 2

mutate: install
	@mkdir -p mutants
	@for m in $(MUTATE_MODULES); do \
		echo "== mutmut: stratagem.$$m (log: mutants/mutmut-$$m.log)"; \
		env -u PYTHONPATH $(BIN)/mutmut run --max-children $(MUTATE_JOBS) "stratagem.$$m.*" \
			> mutants/mutmut-$$m.log 2>&1 || { tail -20 mutants/mutmut-$$m.log; exit 1; }; \
		$(BIN)/python tools/mutation_score.py --survivors stratagem.$$m; \
	done

mutate-score:
	$(BIN)/python tools/mutation_score.py --survivors

bench: install
	$(BIN)/python benchmarks/run_all.py

lint: install
	$(BIN)/ruff check .

clean:
	rm -rf build dist .pytest_cache .ruff_cache .hypothesis mutants src/*.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -print -exec rm -rf {} +
	find . -path ./$(VENV) -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -print -exec rm -f {} +

distclean: clean
	rm -rf $(VENV)
