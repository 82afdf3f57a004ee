# Two entry points (see README): `make demo` runs the main job, `make test` the tests.
# Both create .venv on first use and install everything the project needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

# The CPU build of torch goes in first: it lies on this machine's disk
# (/opt/wheels) and satisfies the `train` extra's range, so pip downloads no CUDA
# build. Elsewhere the same version comes from PyTorch's CPU index.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	-$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/pip install -q "torch==2.13.0+cpu" || \
	  $(BIN)/pip install -q "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
	$(BIN)/pip install -q -e ".[all]"
	touch $(STAMP)

# the paper's experiments at 30 trials x 100 arrivals per run (under 2 minutes); the full size
# (100 trials per run, about 4 minutes here) is `$(BIN)/cone-eval paper --out results/paper-full`
demo: setup
	$(BIN)/cone-eval paper --out results/paper --trials 30 --attackers 100
	@echo "results: results/paper/REPORT.md, results/paper/summary.json, results/paper/*.png"

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python scripts/bench.py --json results/bench.json

clean:
	rm -rf $(VENV) results build *.egg-info
