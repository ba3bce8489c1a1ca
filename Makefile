# The two commands of the README, and what they stand on.
#   make demo   set everything up, then replay the bundled bag through the whole graph
#   make test   set everything up, then ruff + the test suite
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test lint clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(BIN)/dsposer demo --out out/demo

lint: setup
	$(BIN)/ruff check .

# The set-up prepares the hand model, so its tests must run, not skip. The slowest tests are
# listed at the end, so a CI log shows where the suite's time goes.
test: lint
	DSPOSER_REQUIRE_HAND_MODEL=1 $(BIN)/python -m pytest -q --durations=15

clean:
	rm -rf out build
