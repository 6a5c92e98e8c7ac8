# Every target works from nothing on a fresh machine (python3, gcc and cmake present).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup lock libtbb native fmus test test-all test-lowest study figures readme lint clean

# The venv from the lock (every package at its locked version and hash, nothing resolved here),
# then frictwin itself, editable, built with the locked setuptools (no download of a build env).
$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# requirements.lock: pyproject.toml's dependencies with the test and engines extras resolved for
# every platform and Python >= 3.11, with hashes. Run after changing a dependency.
lock: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml --extra test --extra engines --universal --python-version 3.11 \
		--generate-hashes --quiet -o requirements.lock

# Ecos (ecospy) links libtbb.so.12 from Debian's libtbb12. Installed when missing if we are root
# with apt-get; otherwise say why and go on: the tests that need Ecos then report as skipped.
libtbb:
	@if ldconfig -p 2>/dev/null | grep -q 'libtbb\.so\.12 '; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		apt-get update -qq && apt-get install -y -qq libtbb12 >/dev/null \
		|| echo "make setup: could not install libtbb12; the Ecos tests will be skipped"; \
	else echo "make setup: libtbb12 (libtbb.so.12) is missing and cannot be installed here" \
		"(needs root and apt-get); the Ecos tests will be skipped"; fi

# Bytecode of our own modules, as pip writes it for the packages it installs (not for an editable
# install): read even where PYTHONDONTWRITEBYTECODE is set, so a command does not compile its
# ~50 modules every time (about 50 ms of `frictwin run`). A changed module is compiled again in
# memory until the next setup.
setup: $(STAMP) libtbb native
	$(BIN)/python -m compileall -q orchestrator components

# Our native libraries (orchestrator/native/: the crash guard, FMI logger, stepping kernel,
# record layout, metrics loops; `frictwin build` builds them too).
native: $(STAMP)
	$(BIN)/python -c 'from orchestrator.native import build; build()'

fmus: setup
	$(BIN)/frictwin build

# The suite without the slow cross-checks (third-party engines at full length, the 20-seed
# calibration coverage): a few minutes. test-all runs everything.
test: fmus
	$(BIN)/python -m pytest -q -m 'not slow'

test-all: fmus
	$(BIN)/python -m pytest -q

# The wheel with the lowest versions pyproject.toml allows (uv's lowest-direct resolution) in a
# fresh venv: the core commands from an empty folder (.ci/product), then with the extras every
# command (the slow test, offline in the suite, here allowed to fetch). Needs the package registry.
test-lowest: $(STAMP)
	.ci/product --lowest
	UV_OFFLINE=0 $(BIN)/python -m pytest -q -m slow tests/test_package.py -k lowest

study: fmus
	$(BIN)/frictwin study all

# The key figures of docs/results.md (docs/figures/<study>-<figure>.png), from a full run of the studies.
KEY_FIGURES := t1-sine/fig06-speed-estimates.png t1-square/fig10-estimation-errors.png \
	t2-tracking/fig14-tracking-errors.png t2-tracking/fig15-ii-control.png t2-tracking/fig16-sm-control.png \
	hydro-1/fig20-estimation-errors.png hydro-2/fig21-estimation-errors.png

figures: fmus
	$(BIN)/frictwin study all -o results
	mkdir -p docs/figures
	for f in $(KEY_FIGURES); do cp results/$$f docs/figures/$$(echo $$f | tr / -); done

readme: setup
	$(BIN)/python -m components.core.docs docs/fmus.md

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf fmus/fmi2 fmus/fmi3 fmus/.build
