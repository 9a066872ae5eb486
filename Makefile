# Two entry points, each self-contained: it builds .venv and installs avloc into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: a whole mission (see, drive, see again, locate) on the simulated robot.
demo: $(STAMP)
	$(BIN)/avloc run --sim --out runs/demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest -n 2 -q

bench: $(STAMP)
	$(BIN)/avloc bench locate
	$(BIN)/avloc bench nav
	$(BIN)/avloc bench vision

clean:
	rm -rf $(VENV) build *.egg-info
