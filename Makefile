# Two set-up commands for a fresh machine (see README):
#   make demo   installs into .venv and runs the main job (panda-dnn-ism)
#   make test   installs into .venv (with the test extras) and runs the default test suite
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip install --disable-pip-version-check -q
DEMO   ?= panda-dnn-ism
OUT    ?= results/$(DEMO)

.PHONY: demo test test-slow system-deps system-deps-test clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(PIP) -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(PIP) -e '.[test,vision,rl,sweep]'
	touch $@ $(VENV)/.installed

system-deps:
	bash tools/install_system_deps.sh

system-deps-test:
	bash tools/install_system_deps.sh --test

demo: system-deps $(VENV)/.installed
	$(BIN)/dnnism-drake run $(DEMO) --out $(OUT) --overwrite

test: system-deps-test $(VENV)/.installed-test
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 --dist loadscope

# Full-length reproductions of the dissertation's experiments (tens of minutes).
test-slow: system-deps-test $(VENV)/.installed-test
	MPLBACKEND=Agg $(BIN)/python -m pytest -m slow

clean:
	rm -rf $(VENV) results .pytest_cache
