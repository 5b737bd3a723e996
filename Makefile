# Two commands set everything up: `make demo` and `make test`. Both install the package
# (editable, with the dev and plot extras) into .venv; `rbfbot` is then .venv/bin/rbfbot
# (`source .venv/bin/activate` puts it on PATH).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench faults fuzz clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,plot,bench,sweep,fast]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/rbfbot paper --out out/paper

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports --no-cache
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m tools.bench.bench
	$(BIN)/python -m tools.bench.bench_sim
	$(BIN)/python -m tools.bench.bench_daemon
	$(BIN)/python -m tools.bench.bench_loop
	$(BIN)/python -m tools.bench.bench_bus
	$(BIN)/python -m tools.bench.bench_icount

faults: $(STAMP)
	$(BIN)/python -m firmware_py.sil.fault_campaign

# atheris on each parser of outside input (FUZZ_SECONDS each; the fuzz extra).
FUZZ_SECONDS ?= 60
fuzz: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[fuzz]'
	for t in can ascii config command weights; do \
	  $(BIN)/python -m tools.fuzz.fuzz $$t --seconds $(FUZZ_SECONDS) || exit 1; done

clean:
	rm -rf out .pytest_cache
