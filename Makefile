# Every target works on a fresh machine with Python 3.11+: it creates .venv and installs the project.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# `make serve PORT=8001 VIEWER_PORT=8081`, or the same variables in the environment
PORT ?= 8000
VIEWER_PORT ?= 8080

.PHONY: install test lint demo serve clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,bench,ray]'
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/dfsph run dam_break_small --time 0.5 --out runs/demo

serve: $(STAMP)
	$(BIN)/dfsph serve --demo --port $(PORT) --viewer-port $(VIEWER_PORT)

clean:
	rm -rf $(VENV) runs
