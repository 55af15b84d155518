# The two set-up commands a new user runs: `make demo` and `make test`.
# Each creates .venv when missing and installs the project with its test extra.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test browser bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m controller.cli.demo

test: $(STAMP) browser
	$(BIN)/python -m pytest

# The desk's end-to-end tests drive a headless Chromium. The suite never installs system packages itself:
# this step does, where it can (root and apt-get: Debian's chromium), and says so; elsewhere those tests skip
# with the reason. Never fails `make test`.
browser:
	@if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then \
		echo "make browser: chromium at $$(command -v chromium || command -v chromium-browser)"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "make browser: installing Debian's chromium for the desk's browser tests (apt-get install chromium)"; \
		export DEBIAN_FRONTEND=noninteractive; \
		apt-get install -y -q --no-install-recommends chromium >/dev/null 2>&1 || \
		{ apt-get update -q >/dev/null 2>&1 && apt-get install -y -q --no-install-recommends chromium >/dev/null 2>&1; } || \
		echo "make browser: apt-get install chromium failed; the desk's browser tests will skip"; \
	else \
		echo "make browser: no chromium, and no root apt-get to install it; the desk's browser tests will skip"; \
	fi

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python -m tests.benchmarks

clean:
	rm -rf $(VENV) .pytest_cache build dist *.egg-info
