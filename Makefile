VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test test-slow lint bench

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/orchardnav demo

test: setup lint
	$(PY) -m pytest -q -n auto

test-slow: setup
	$(PY) -m pytest -q -n auto -m slow

lint: setup
	$(VENV)/bin/ruff check src tests
	$(VENV)/bin/lint-imports --no-cache

bench: setup
	$(VENV)/bin/orchardnav bench sim --json
	$(VENV)/bin/orchardnav bench data --json
	$(VENV)/bin/orchardnav bench train --json
