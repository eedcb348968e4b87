# SGCP-DES. `make run` and `make test` set everything up themselves.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
SCEN    ?= scenarios/intersection.toml
OUT     ?= runs
SGCP    := $(BIN)/sgcp-des

.PHONY: install run test bench sweep reproduce ablations report validate equivalence lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(SGCP) run $(SCEN) --out $(OUT)/default
	$(SGCP) report $(OUT)/default

# the suite on every core (pytest-xdist; whole files per worker, so a module's shared fixture is
# built once); make test TEST_JOBS=0 runs it in this one process
TEST_JOBS ?= auto
test: $(STAMP)
	$(BIN)/python -m pytest -x -p no:cacheprovider -n $(TEST_JOBS) --dist loadfile

# e.g. make bench BENCH_ARGS="--quick" or BENCH_ARGS="--sumocfg path/to/run.sumocfg"
BENCH_ARGS ?=
bench: $(STAMP)
	$(BIN)/python -m analysis.benchmark $(BENCH_ARGS)

# make sweep SWEEP=my_sweep.toml OUT=results/mine  (OUT given: the sweep directory; default
# results/<sweep name>); the report goes to a new folder reports/<sweep directory name>
SWEEP   ?= scenarios/sweeps/sensitivity.toml
SWEEP_OUT ?= $(if $(filter command line environment,$(origin OUT)),$(OUT),results/$(basename $(notdir $(SWEEP))))

sweep: $(STAMP)
	$(SGCP) sweep $(SWEEP) --out $(SWEEP_OUT)
	$(SGCP) report $(SWEEP_OUT)

reproduce: $(STAMP)
	$(SGCP) sweep scenarios/sweeps/reproduce.toml --out results/reproduce
	$(SGCP) report results/reproduce
	$(SGCP) sweep scenarios/sweeps/reproduce_town03.toml --out results/reproduce_town03
	$(SGCP) report results/reproduce_town03

ablations: $(STAMP)
	$(SGCP) sweep scenarios/sweeps/ablations.toml --out results/ablations
	$(SGCP) report results/ablations

# 5 highway cases x 3 seeds x 10 s (about 7 min of runs + 2 min of report on 2 busy cores):
# PRR, CBR, loss causes vs distance per case and, for scenarios/validation/peers/*.csv, the
# side-by-side peer tables
validate: $(STAMP)
	$(SGCP) sweep scenarios/validation/validate.toml --out results/validation
	$(SGCP) report results/validation

report: $(STAMP)
	$(SGCP) report $(OUT)/default

# statistical equivalence of two source trees on the validation cases (a change of
# random-number use or summation order): make equivalence OLD=/path/to/old/checkout
# [NEW=.] [EQ_OUT=results/equivalence] [EQ_ARGS="--seeds 1-10 --duration 4"]
OLD     ?= .
NEW     ?= .
EQ_OUT  ?= results/equivalence
EQ_ARGS ?=
equivalence: $(STAMP)
	$(if $(filter-out .,$(OLD)),,$(error make equivalence: give OLD=<checkout of the old code>))
	$(BIN)/python -m analysis.equivalence --old $(OLD) --new $(NEW) --out $(EQ_OUT) $(EQ_ARGS)

# style and complexity (ruff, C90 max 15), types (mypy over sgcp_des and analysis, config in
# pyproject.toml) and the layer order of the imports (import-linter contract in pyproject.toml)
# (all three run; the target fails if any of them does)
lint: $(STAMP)
	@status=0; \
	$(BIN)/ruff check sgcp_des analysis tests || status=1; \
	$(BIN)/python -m mypy || status=1; \
	$(BIN)/lint-imports || status=1; \
	exit $$status

clean:
	rm -rf $(VENV) runs results .cache
