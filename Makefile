# Two entry points for users: `make demo` and `make test`. Each builds .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: install demo test bench clean

$(STAMP): pyproject.toml setup.py $(wildcard src/aircatch/*/*.pyx src/aircatch/*/*.pxd)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

# Trial 2 of the randomised collaborative scenario: one the current mission captures with rendered
# cameras (at 37.1 s simulated; docs/reproduction.md has the campaign figures, where 8 % of the
# collaborative trials are not yet caught).
demo: $(STAMP)
	$(BIN)/aircatch run collaborative --seed 2 --camera render --out runs/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/aircatch bench world
	$(BIN)/aircatch bench perception

clean:
	rm -rf $(VENV) runs
