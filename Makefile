# Two entry points (see README): `make demo` runs the main job, `make test` the tests.
# Both create .venv on first use and install everything the project needs, at the
# versions of the lock (requirements/dev.lock), so a fresh machine gets exactly the
# versions the suite passed with.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements/dev.lock
TORCH := requirements/torch-cpu.txt
UV_VERSION := 0.13.15
# the pinned CPU build of torch (the one line of $(TORCH) that is not a comment)
TORCH_PIN = $(shell grep -v '^\#' $(TORCH))
# Debian's Chromium, the headless browser of tests/test_docs.py (playwright drives it;
# playwright's own browser downloads are not used)
CHROMIUM := /usr/bin/chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup demo test lint bench docs lock test-latest clean

setup: $(STAMP) $(CHROMIUM)

# The CPU build of torch goes in first: it lies on this machine's disk
# (/opt/wheels) and satisfies the lock, so pip downloads no CUDA build. Elsewhere
# the same version comes from PyTorch's CPU index. Then the project, every
# package constrained (pip -c) to the lock's version.
define install_into
	$(PYTHON) -m venv $(1)
	-$(1)/bin/python -m pip install -q --upgrade pip
	$(1)/bin/pip install -q $(2) "$(TORCH_PIN)" || \
	  $(1)/bin/pip install -q $(2) "$(TORCH_PIN)" --index-url https://download.pytorch.org/whl/cpu
	$(1)/bin/pip install -q $(2) -e ".[all]"
endef

$(STAMP): pyproject.toml $(LOCK) $(TORCH)
	$(call install_into,$(VENV),-c $(LOCK))
	touch $(STAMP)

# installed once, when the machine has no Chromium (a fresh machine's package lists may
# be empty or old: then apt-get update first)
$(CHROMIUM):
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium || \
	  ($(SUDO) apt-get update -q && \
	   $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium)

# the paper's experiments at 30 trials x 100 arrivals per run (under 30 s); the full size
# (100 trials per run, about 1.5 minutes here) is `$(BIN)/cone-eval paper --out results/paper-full`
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

# The documentation site (mkdocs.yml, docs/) into site/; --strict makes every warning an
# error. tests/test_docs.py builds it too, runs its code blocks and opens it in Chromium.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# Regenerate the lock from pyproject.toml's ranges: the closure of `.[all]` for
# CPython 3.11 on x86_64 Linux, torch the CPU build from /opt/wheels (or
# TORCH_WHEELS=DIR). Then `make setup` reinstalls.
TORCH_WHEELS ?= /opt/wheels
# uv runs from its own small venv, so a broken lock never stops its own repair.
lock:
	test -x .venv-lock/bin/uv || ($(PYTHON) -m venv .venv-lock && \
	  .venv-lock/bin/pip install -q "uv==$(UV_VERSION)")
	.venv-lock/bin/uv pip compile pyproject.toml --extra all -c $(TORCH) \
	  --find-links $(TORCH_WHEELS) --python-version 3.11 \
	  --python-platform x86_64-manylinux_2_28 --annotation-style line \
	  --custom-compile-command "make lock" -o $(LOCK)

# The suite against the newest releases the ranges admit, in a separate venv
# without the lock: drift seen on purpose, not by surprise on a fresh machine.
test-latest: $(CHROMIUM)
	rm -rf .venv-latest
	$(call install_into,.venv-latest,)
	.venv-latest/bin/pip freeze --exclude-editable > .venv-latest/versions.txt
	.venv-latest/bin/ruff check .
	.venv-latest/bin/python -m pytest -q -n 2 -p no:cacheprovider

clean:
	rm -rf $(VENV) .venv-latest .venv-lock results build site *.egg-info
