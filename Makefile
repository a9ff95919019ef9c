# Two commands on a fresh machine with Python 3.11 and pip:
#   make run    - a short tutored Breakout training that ends with the accuracy report and
#                 the learned policy playing alone
#   make test   - the test suite (unit tests + bounded learning checks), ruff and mypy
# Both create .venv and install the project into it first.

PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# One torch/BLAS thread per process: small networks are fastest that way, and two threads
# on a core another process holds collapse 3-10x (docs/benchmarks.md). Tests run 2 workers.
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

RUN_DIR ?= runs/quickstart
RUN_STEPS ?= 30000

.PHONY: install browser run test lint clean

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

# The HTML report's test opens it in a real headless browser: Debian's chromium (apt, only when
# the binary is missing), driven by playwright (the `report` extra above). The test fails,
# never skips, without them, so CI installs them here.
CHROMIUM ?= /usr/bin/chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
$(CHROMIUM):
	@command -v apt-get >/dev/null 2>&1 || { echo "need $(CHROMIUM) (headless chromium) for the HTML report test; install it, or make CHROMIUM=/path/to/chromium"; exit 1; }
	$(SUDO) apt-get update -qq
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium

browser: $(CHROMIUM)

install: $(STAMP)

# A finished run is reported again rather than retrained (rm -r $(RUN_DIR) to retrain); an
# interrupted one resumes from its checkpoint.
run: $(STAMP)
	@if $(BIN)/python -c "import json,sys; sys.exit(json.load(open('$(RUN_DIR)/run.json')).get('status') != 'finished')" 2>/dev/null; \
	then echo "$(RUN_DIR) holds a finished run (rm -r $(RUN_DIR) to train again)"; \
	else $(BIN)/knowfn train --env breakout --rules rules/breakout.yaml --preset cpu --steps $(RUN_STEPS) --out $(RUN_DIR); fi
	$(BIN)/knowfn report $(RUN_DIR)
	$(BIN)/knowfn eval $(RUN_DIR) --rules rules/breakout.yaml

test: $(STAMP) $(CHROMIUM)
	KNOWFN_CHROMIUM=$(CHROMIUM) $(BIN)/python -m pytest -n 2 -q
	$(BIN)/ruff check .
	$(BIN)/mypy

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
