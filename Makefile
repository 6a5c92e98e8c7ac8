# Every target works from nothing on a fresh machine (python3, gcc and cmake present).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup libtbb fmus test study readme lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,engines]'
	touch $(STAMP)

# Ecos (ecospy) links libtbb.so.12 from Debian's libtbb12. Installed when missing if we are root
# with apt-get; otherwise say why and go on: the tests that need Ecos then report as skipped.
libtbb:
	@if ldconfig -p 2>/dev/null | grep -q 'libtbb\.so\.12 '; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		apt-get update -qq && apt-get install -y -qq libtbb12 >/dev/null \
		|| echo "make setup: could not install libtbb12; the Ecos tests will be skipped"; \
	else echo "make setup: libtbb12 (libtbb.so.12) is missing and cannot be installed here" \
		"(needs root and apt-get); the Ecos tests will be skipped"; fi

setup: $(STAMP) libtbb

fmus: setup
	$(BIN)/frictwin build

test: fmus
	$(BIN)/python -m pytest -q

study: fmus
	$(BIN)/frictwin study all

readme: setup
	$(BIN)/python -m components.core.docs README.md

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf fmus/fmi2 fmus/fmi3 fmus/.build
