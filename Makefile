# Every target works from nothing on a fresh machine (python3, gcc and cmake present).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup fmus test study readme lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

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
