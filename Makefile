VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup demo test test-slow lint bench

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/orchardnav demo

test: setup lint
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

lint: setup
	$(VENV)/bin/ruff check src tests

bench: setup
	$(VENV)/bin/orchardnav bench sim --json
	$(VENV)/bin/orchardnav bench data --json
	$(VENV)/bin/orchardnav bench train --json
