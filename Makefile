# The two commands of the README. Each bootstraps .venv on a machine with python3 and make.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test paper lint typecheck contracts unit bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check latsim tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy --strict latsim

contracts: $(STAMP)
	$(BIN)/lint-imports

unit: $(STAMP)
	$(BIN)/pytest -q

test: lint typecheck contracts unit

paper: $(STAMP)
	$(BIN)/latsim sweep scenarios/paper.toml --out reports/paper

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_executors.py
	$(BIN)/python benchmarks/bench_knn.py
	$(BIN)/python benchmarks/bench_camera.py
	$(BIN)/python benchmarks/bench_ft.py --report
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache .hypothesis
