# `make run` evaluates the shipped 7x7 checkpoint on the shipped test set, then the headline: Maze3D with unseen
# textures in the paper's setting on 50 of its 1000 test episodes (README, "Quick start"); `make test` runs every test,
# `make test-fast` those not marked slow (tests over about 10 s on 2 cores).
# Each creates .venv on first use, installing pinned versions from constraints.txt.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast bench

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/anl eval maze2d -m 7 -l 15
	$(BIN)/anl eval --unseen-textures -n 50

test: $(STAMP)
	$(BIN)/python -m pytest

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

bench: $(STAMP)
	$(BIN)/anl bench filter
