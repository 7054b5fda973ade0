# grimgep: setup, main job, tests. Everything goes into a virtual environment in the checkout.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# CPU build of torch, installed before anything that depends on torch (it lies on this disk).
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.grimgep-installed

.PHONY: setup run test test-unit lint docs docs-serve test-slow bench wheel-check clean-venv

# Debian packages for headless OpenGL (EGL + Mesa llvmpipe) used by Explore3D's MiniWorld renderer.
GL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libglu1-mesa libgl1 libfreetype6 libfontconfig1
# Debian's Chromium, for the test that opens the built site from disk (tests/test_site_offline.py);
# installed by `make test` only, so `make run` does not wait for it.
BROWSER_PACKAGES := chromium
BROWSER_STAMP := $(VENV)/.grimgep-browser

$(STAMP): pyproject.toml Makefile
	@if command -v apt-get >/dev/null && ! dpkg -s $(GL_PACKAGES) >/dev/null 2>&1; then \
		echo "installing headless OpenGL packages: $(GL_PACKAGES)"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(GL_PACKAGES) >/dev/null; \
	fi
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q "$(TORCH)"
	$(PIP) install -q -e ".[all,test,docs]"
	touch $(STAMP)

setup: $(STAMP)

$(BROWSER_STAMP): $(STAMP)
	@if command -v apt-get >/dev/null && ! dpkg -s $(BROWSER_PACKAGES) >/dev/null 2>&1; then \
		echo "installing $(BROWSER_PACKAGES) for the offline-site test"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(BROWSER_PACKAGES) >/dev/null; \
	fi
	touch $(BROWSER_STAMP)

## The main job on its built-in default (`grimgep train` with no preset is `demo`).
run: setup
	$(VENV)/bin/grimgep train demo

## What CI runs: lint and format check, the documentation site (strict), then both tiers of the
## fast suite (unit + integration) on two pytest-xdist workers (tests/conftest.py: the sweep tests
## run one after another on one of them).
test: lint docs $(BROWSER_STAMP)
	$(PY) -m pytest -q -n 2 --dist loadgroup --durations=15

## The documentation site into site/ (mkdocs-material, mkdocstrings), strict: a broken link, a
## missing page or reference, or a docstring that does not render fails the build. Not --quiet:
## that drops mkdocs' warnings before strict mode can count them, and the build passes.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

docs-serve: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs serve

## The unit tier alone (seconds per test: no trainings, subprocesses, MiniWorld or Ray).
test-unit: setup
	$(PY) -m pytest -q -m "not slow and not integration"

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

## The wheel builds and installs into a new virtual environment (CPU torch first), where
## `grimgep --version` and `grimgep train tiny` run from outside the checkout (CI runs it).
wheel-check:
	bash dev/wheel_check.sh

## Slow learning checks, marked `slow`.
test-slow: setup
	$(PY) -m pytest -q -m slow

bench: setup
	$(PIP) install -q -e ".[all,test,bench]"
	$(PY) benchmarks/bench_playground.py
	$(PY) benchmarks/bench_sac.py
	$(PY) benchmarks/bench_epoch.py --preset paper

clean-venv:
	rm -rf $(VENV)
