# Two entry points, each self-contained: it builds .venv and installs avloc into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint bench fuzz clean reference-run

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: a whole mission (see, drive, see again, locate) on the simulated robot,
# through the hardware-in-the-loop rig (avloc's real serial drivers on ptys, the camera
# over MJPEG). Exit 4 (a mission that ended without meeting its tolerance) still prints
# what it located. `avloc run --sim` is the same mission in-process, in simulated time.
# Seed 0 (the simulated sensors and the rig's faults); the encoder fail-safe at 1.5 s, not
# the hardware's 0.5 s: on a loaded shared machine the ptys' encoder stream has gaps
# up to ~0.6 s with nothing wrong (README, `avloc run` > Through the rig).
demo: $(STAMP)
	rm -rf runs/demo
	$(BIN)/avloc run --hil 1 --seed 0 --set mission.failsafe.encoders_timeout_s=1.5 \
	    --out runs/demo || test $$? -eq 4

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/pytest -n 2 -q -m "not slow"

# The long forms of the statistical checks (their quick forms run in `make test`).
test-slow: $(STAMP)
	$(BIN)/pytest -n 2 -q -m slow

# The fuzz suite at full strength: >= 100,000 randomised hostile inputs over every entry
# point that reads outside data (tests/fuzz, slow regressions included; the suite runs about
# a thousand). Niced: it shares the machine. Examples per test: the statistics at the end.
fuzz: $(STAMP)
	AVLOC_FUZZ=1 nice -n 10 $(BIN)/pytest -n 2 -q tests/fuzz --hypothesis-show-statistics \
		-p no:cacheprovider

bench: $(STAMP)
	$(BIN)/avloc bench locate
	$(BIN)/avloc bench nav
	$(BIN)/avloc bench vision

# The run under tests/data/ whose replay must reproduce its stored result; regenerate it
# only when a change is meant to alter results (and say so in the commit).
reference-run: $(STAMP)
	rm -rf tests/data/reference_run
	$(BIN)/avloc run --sim --seed 0 --target-east 3 --target-north 12 \
	    --set mission.report.plot=false --set mission.report.annotate=false \
	    --out tests/data/reference_run --json > /dev/null

clean:
	rm -rf $(VENV) build *.egg-info
