# `make run` and `make test` each set up .venv from pyproject.toml when it is missing or stale.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# One BLAS thread per process: the test workers and sweeps run one process per core.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

.PHONY: run full test lint bench docs docs-figures clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is needed, found " + sys.version.split()[0])'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# the whole reproduction at reduced sizes, on built-in defaults (under 10 minutes on 2 cores)
run: $(STAMP)
	$(BIN)/python -m studies reproduce --quick --out results

# the thesis's sizes (125 evaluation runs, 5-150 sheep, ...): 40-75 minutes on 2 cores
full: $(STAMP)
	$(BIN)/python -m studies reproduce --full --out results/full

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python -m studies.performance all

DOCS_STAMP := $(VENV)/.installed-docs
$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# the study pages' figures from the last `make full`
docs-figures: $(STAMP)
	$(BIN)/python docs/_tools/study_figures.py results/full

clean:
	rm -rf $(VENV) results .pytest_cache
