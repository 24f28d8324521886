# gspnr developer commands. `make demo` and `make test` do all set-up on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    := out/demo

.PHONY: install demo test bench schemas system-deps clean reproduce

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[test,storm,ros]'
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
	$(BIN)/gspnr simulate $(OUT)/net.json -p $(OUT)/policy.npz -p random --runs 100 --horizon 1000 --seed 1 -o $(OUT)/sim
	$(BIN)/gspnr evaluate $(OUT)/net.json -p $(OUT)/policy.npz -p random --objective average
	@echo "demo artifacts in $(OUT)/"

test: install system-deps
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python bench/compose_scaling.py
	$(BIN)/python bench/solve_scaling.py
	$(BIN)/python -m gspnr_cli.interop.storm models/solar_farm.yaml --objective average
	$(BIN)/python bench/simulate_events.py

# The seed paper's solar-farm comparison (Section 3.6, Figure 15): GSPNR policies (discounted as
# in the paper, and long-run average) against random, a handcrafted greedy policy and MOPN.
SF   := out/solar_farm
SEED ?= 1
reproduce: install
	@mkdir -p $(SF)
	$(BIN)/gspnr compose models/solar_farm.yaml -o $(SF)/net.json
	$(BIN)/gspnr solve $(SF)/net.json -o $(SF)/gspnr_discounted.npz --json > $(SF)/solve_discounted.json
	$(BIN)/gspnr solve $(SF)/net.json --objective average -o $(SF)/gspnr_average.npz --json > $(SF)/solve_average.json
	$(BIN)/gspnr solve $(SF)/net.json --untimed -o $(SF)/mopn.npz --json > $(SF)/solve_mopn.json
	$(BIN)/gspnr simulate $(SF)/net.json -p random -p models/solar_farm_handcrafted.yaml -p $(SF)/mopn.npz \
	  -p $(SF)/gspnr_discounted.npz -p $(SF)/gspnr_average.npz --runs 200 --horizon 3600 --seed $(SEED) \
	  --track 'FinishedInspect_*' -o $(SF)/sim
	$(BIN)/gspnr evaluate $(SF)/net.json -p random -p models/solar_farm_handcrafted.yaml -p $(SF)/mopn.npz \
	  -p $(SF)/gspnr_discounted.npz -p $(SF)/gspnr_average.npz --objective average --json > $(SF)/evaluate.json
	$(BIN)/python scripts/solar_farm_table.py $(SF) | tee $(SF)/table.md
	@echo "solar-farm comparison in $(SF)/ (sim/summary.json, sim/firings.png, table.md)"

schemas: install
	$(BIN)/gspnr schema -o schemas

clean:
	rm -rf out .pytest_cache
