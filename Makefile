# lerobot-flowcontrol: `make demo` and `make test` set up .venv (Python >= 3.12) on first use.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE ?= 1

# The first Python >= 3.12 found: python3.12/python3.13/python3 on PATH, then pyenv's (oldest first).
find_python = for c in python3.12 python3.13 python3; do \
	  if command -v $$c >/dev/null 2>&1 && $$c -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then echo $$c; exit 0; fi; done; \
	for v in $$(pyenv versions --bare 2>/dev/null | grep -E '^3\.(1[2-9])' | sort -V); do \
	  if PYENV_VERSION=$$v python3 -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then echo "env PYENV_VERSION=$$v python3"; exit 0; fi; done; \
	exit 1

.PHONY: demo test test-fast lint venv system clean

$(STAMP): pyproject.toml
	@if [ ! -x $(PY) ]; then \
	  PYBIN="$$($(find_python))" || { echo "error: no Python >= 3.12 found (install one, or set VENV to an existing venv)"; exit 1; }; \
	  echo "creating $(VENV) with $$PYBIN"; $$PYBIN -m venv $(VENV); fi
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/lerobot-flowcontrol demo --robot both

# The system packages the end-to-end tests use (Xvfb, xdotool, Chromium, its driver, the FFmpeg
# libraries torchcodec loads): installed as root with apt-get when missing, else one line naming them.
system: $(STAMP)
	@scripts/setup_system.sh $(PY)

# The system set-up, ruff as LeRobot configures it, then every test (unit and end-to-end), with the slowest listed.
test: system lint
	$(PY) -m pytest -q --durations=15

# The unit loop: no subprocess, under 2 minutes (the closed-loop unit tests marked slow run in `make test`).
test-fast: $(STAMP)
	$(PY) -m pytest -q tests/unit -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) outputs .pytest_cache
