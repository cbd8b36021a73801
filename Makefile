# Two commands matter: `make run` and `make test`. Both install what is missing first.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stamp-install
# The web UI's browser modules (three.js, iwer), installed exactly as webui/package-lock.json says.
WEBUI_STAMP := webui/node_modules/.stamp-npm
# The web UI's unit tests (view functions and helpers, no browser): Node's own test runner.
WEBUI_TEST := node --test webui/test/*.test.mjs
# Debian packages the stack needs (checked with dpkg, installed when missing): open3d loads
# libusb, the browser tests drive Debian's chromium, the web UI's packages come from npm.
APT_PACKAGES ?= libusb-1.0-0 chromium
NPM_PACKAGES := $(shell command -v npm >/dev/null 2>&1 || echo nodejs npm)

.PHONY: run test test-fast install lint format bench fuzz screenshots clean system-deps

run: install
	$(BIN)/avstudio serve --data-dir data

test: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(WEBUI_TEST)
	$(BIN)/python -m pytest

# The unit tier (< 2 min): no real processes, no browser, no closed loop, no long training
# (markers `process` in tests/conftest.py, `e2e`, `slow`). `make test` runs everything.
test-fast: install
	$(BIN)/ruff check .
	$(WEBUI_TEST)
	$(BIN)/python -m pytest -q -n 2 -m "not slow and not e2e and not process"

install: system-deps $(STAMP) $(WEBUI_STAMP)

$(VENV)/bin/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found; install Python 3.11"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

$(WEBUI_STAMP): webui/package-lock.json | system-deps
	npm ci --prefix webui --no-audit --no-fund
	@touch $@

system-deps:
	@missing=""; for p in $(APT_PACKAGES) $(NPM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages:$$missing"; \
		SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

lint:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

format:
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: install
	$(BIN)/python bench/twin_step.py

# schemathesis against a fresh `avstudio serve`: all checks, with and without the token.
fuzz: install
	$(BIN)/python bench/fuzz_api.py --examples $(or $(EXAMPLES),50)

# The docs' screenshots (docs/screenshots/*.png): a fresh seeded studio in headless Chromium.
screenshots: install
	$(BIN)/python docs/screenshots/take.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
