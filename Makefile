# Two entry points for users: `make demo` and `make test`. Each builds .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: install demo test bench clean browser

$(STAMP): pyproject.toml setup.py $(wildcard src/aircatch/*/*.pyx src/aircatch/*/*.pxd)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

# Trial 1 of the randomised collaborative scenario: one the camera model captures (29.1 s), and that
# rendered cameras captured at 38.0 s simulated with the mission before the fifteenth round (not
# flown rendered since). Not every trial is: of trials 1-3 flown rendered, 2 and 3 ended in
# collisions that the camera model does not see (docs/reproduction.md, Not yet measured).
demo: $(STAMP)
	$(BIN)/aircatch run collaborative --seed 1 --camera render --out runs/demo

# The results page's browser test needs Debian's chromium and chromium-driver: installed where
# apt-get runs as root; elsewhere that test skips and says why.
browser:
	@if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing chromium and chromium-driver for the browser test"; \
	    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver; } \
	      >/dev/null 2>&1 || echo "chromium could not be installed: the browser test will skip"; \
	  else \
	    echo "no chromium and no apt-get as root: the browser test will skip"; \
	  fi; \
	fi

test: $(STAMP) browser
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/aircatch bench world
	$(BIN)/aircatch bench perception

clean:
	rm -rf $(VENV) runs
