# Every target works on a fresh machine with Python 3.11+: it creates .venv and installs the project.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# `make serve PORT=8001 VIEWER_PORT=8081`, or the same variables in the environment
PORT ?= 8000
VIEWER_PORT ?= 8080

# `make test` and `make check` spread the tests over this many pytest-xdist workers (CI has 2 cores)
TEST_WORKERS ?= 2
# tests of one xdist_group (tests/conftest.py) run on one worker: one Ray instance, one Chromium at a time
PYTEST_PARALLEL = -n $(TEST_WORKERS) --dist loadgroup

.PHONY: install test check pictures lint demo serve clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,bench,ray]'
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

# the whole suite: what CI runs
test: $(STAMP) lint
	$(BIN)/python -m pytest -q $(PYTEST_PARALLEL)

# the edit-test loop: lint and the fast tests (no browser, Ray, server process, CLI process or long simulation)
check: $(STAMP) lint
	$(BIN)/python -m pytest -q $(PYTEST_PARALLEL) -m "not slow and not browser"

# the README's pictures: the browser tests that take them, writing them into docs/images (commit what changed)
# the browser's pictures; with PICTURES_DATA=DIR/pictures.npz (from `python -m benchmarks.pictures collect` on a GPU) the GPU ones too;
# the floating box's curves from a CPU run (5 minutes)
pictures: $(STAMP)
	DFSPH_DOCS_IMAGES=$(CURDIR)/docs/images $(BIN)/python -m pytest -q tests/test_browser_dashboard.py tests/test_browser_viewer.py
	if [ -n "$(PICTURES_DATA)" ]; then $(BIN)/python -m benchmarks.pictures render $(PICTURES_DATA) --images docs/images; fi
	$(BIN)/dfsph run examples/floating_box.yaml --device cpu --out runs/floating_box --quiet && $(BIN)/python examples/plot_floating_box.py runs/floating_box/series.csv docs/images/floating_box.png

demo: $(STAMP)
	$(BIN)/dfsph run dam_break_small --time 0.5 --out runs/demo

serve: $(STAMP)
	$(BIN)/dfsph serve --demo --port $(PORT) --viewer-port $(VIEWER_PORT)

clean:
	rm -rf $(VENV) runs
