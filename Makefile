# Two entry points (README quick start):
#   make demo   set up .venv, install, run the main job (the quick benchmark suite)
#   make test   set up .venv with the dev extras, run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# The CPU build of torch from the machine's wheel cache; installed before the project so that
# the project's plain 'torch' requirement is already satisfied and no CUDA build is pulled.
TORCH  ?= torch==2.13.0
OUT    ?= runs/demo

.PHONY: demo test venv install install-dev lint notebooks clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.torch: $(BIN)/python
	$(BIN)/pip install --quiet "$(TORCH)"
	touch $@

$(VENV)/.installed: $(VENV)/.torch pyproject.toml
	$(BIN)/pip install --quiet -e ".[fast,onnx]"
	touch $@

$(VENV)/.installed-dev: $(VENV)/.torch pyproject.toml
	$(BIN)/pip install --quiet -e ".[dev,fast,onnx,notebooks]"
	touch $@ $(VENV)/.installed

venv: $(BIN)/python
install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

demo: install
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/xionet-sim demo --out $(OUT)

test: install-dev
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q $(PYTEST_ARGS)

notebooks: install-dev
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python notebooks/build_notebooks.py

lint: install-dev
	$(BIN)/ruff check xionet_sim tests benchmarks

clean:
	rm -rf $(VENV) build *.egg-info
