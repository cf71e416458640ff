# Two commands: `make serve` (set up + run the main job) and `make test` (set up + lint + all tests).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup serve demo test test-fast lint clean

$(BIN)/uavplan: pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required (set PYTHON=...)")'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e '.[dev]'
	@touch $(BIN)/uavplan

setup: $(BIN)/uavplan

HOST ?= 127.0.0.1
PORT ?= 8000

# The main job: the planning web service (SQLite + an embedded worker), http://$(HOST):$(PORT)/docs
serve: setup
	$(BIN)/uavplan serve --host $(HOST) --port $(PORT)

# A plan of a generated mission, written with its plot to demo/.
demo: setup
	$(BIN)/uavplan demo -o demo

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: lint
	$(BIN)/pytest

# The edit loop: every test not marked slow (1,049 tests, 85 s here); `make test` runs them all (1,333).
test-fast: setup
	$(BIN)/pytest -m "not slow"

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache .mypy_cache .hypothesis
