# `make demo` and `make test` set up .venv on first use (torch first, pinned by TORCH, then the package).
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
TORCH  ?= torch==2.13.0

.PHONY: demo test test-all test-browser lint clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check $(TORCH)
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/corerl train --preset quick --task metaworld/button-press --method core --steps 15000 --eval-every 2500

test: $(STAMP)
	$(PY) -m pytest -m "not slow and not browser" -q -n 2 --dist loadgroup --durations=15

test-all: $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev,bench,browser]"
	$(PY) -m pytest -q

# Debian's Chromium and ChromeDriver (apt, as root), selenium, then the labeling page driven in headless Chromium.
test-browser: $(STAMP)
	command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver)
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[dev,browser]"
	$(PY) -m pytest -m browser -q tests/test_human_teacher.py

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests
	$(VENV)/bin/ruff format --check src tests

clean:
	rm -rf $(VENV) .pytest_cache
