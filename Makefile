# gspnr developer commands. `make demo` and `make test` do all set-up on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    := out/demo

.PHONY: install demo test bench schemas system-deps clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[test,storm]'
	@touch $(STAMP)

install: $(STAMP)

# Graphviz's `dot` renders SVG/PNG; installed from Debian's packages when missing and we are root.
system-deps:
	@bash scripts/system-deps.sh

demo: install system-deps
	$(BIN)/gspnr validate models/cleaning.yaml maps/three_rooms.yaml
	$(BIN)/gspnr compose models/cleaning.yaml --map maps/three_rooms.yaml -o $(OUT)/net.json
	$(BIN)/gspnr info $(OUT)/net.json
	$(BIN)/gspnr render $(OUT)/net.json -o $(OUT)/net.dot
	@if command -v dot >/dev/null; then $(BIN)/gspnr render $(OUT)/net.json -o $(OUT)/net.svg; \
	  else echo "(Graphviz 'dot' not found: skipped $(OUT)/net.svg)"; fi
	$(BIN)/gspnr solve $(OUT)/net.json -o $(OUT)/policy.npz
	$(BIN)/gspnr policy show $(OUT)/policy.npz --net $(OUT)/net.json --limit 10
	@echo "demo artifacts in $(OUT)/"

test: install system-deps
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python bench/compose_scaling.py
	$(BIN)/python bench/solve_scaling.py

schemas: install
	$(BIN)/gspnr schema -o schemas

clean:
	rm -rf out .pytest_cache
