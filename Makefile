# Quickstart: `make sim` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    := out

.PHONY: sim dash test test-fast fuzz lint bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "mailbot needs Python 3.11 or newer; found " + sys.version.split()[0])'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP)

# One simulated delivery on the bundled carleton map, drawn to $(OUT)/sim.png: Steacie → Library,
# 269 m through two junctions, a left at UC and a right at Azrieli/Tory (about 640 s simulated,
# a minute of wall time).
sim: $(STAMP)
	@mkdir -p $(OUT)
	$(BIN)/mailbot sim --map carleton --from Steacie --to Library --seed 1 --plot $(OUT)/sim.png

# The operator's dashboard on a simulated robot in this process (no broker): d sends a delivery.
dash: $(STAMP)
	$(BIN)/mailbot dash --sim

# pytest exits 5 when it collects nothing; that must fail loudly, not look like a pass. The suite
# runs on every core (pytest-xdist), a test file to a worker (module fixtures are set up once),
# and names its slowest tests at the end.
test: $(STAMP)
	@$(BIN)/python -m pytest -q -n auto --dist loadfile --durations=15; status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test: pytest collected no tests" >&2; fi; \
	exit $$status

# The inner loop: everything except tests marked slow (pyproject.toml). `make test` and CI run all.
test-fast: $(STAMP)
	@MAILBOT_FUZZ_EXAMPLES=100 $(BIN)/python -m pytest -q -n auto --dist loadfile -m "not slow"; status=$$?; \
	if [ $$status -eq 5 ]; then echo "make test-fast: pytest collected no tests" >&2; fi; \
	exit $$status

# The fuzz suite alone (tests/fuzz/, 2000 examples per property): its size and time.
fuzz: $(STAMP)
	$(BIN)/python -m pytest -q -m fuzz --durations=0 --durations-min=0.5 tests/fuzz

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m benchmarks.planner
	$(BIN)/python -m benchmarks.perception speed
	$(BIN)/python -m benchmarks.perception wall
	$(BIN)/python -m benchmarks.perception beacon

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis
