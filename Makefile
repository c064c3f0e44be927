# flycam: the two commands are `make run` (the main job) and `make test`.
# Both set the workspace up first (launch_scripts/setup.sh: venv, pinned wheels, msgs build);
# the setup is idempotent and takes well under 10 s when everything is in place.

SHELL := /bin/bash
RUN_ARGS ?=
TEST_ARGS ?=

.PHONY: setup run test lint clean help figures px4 test-px4 run-px4

help:
	@echo "make run   - a formation run (N=6, LT, lockstep, rendered): bag + judge report under runs/"
	@echo "make test  - lint + the whole test suite"
	@echo "make setup - only the setup (venv, wheels, flycam_msgs build)"
	@echo "make lint  - ruff + mypy"
	@echo "make figures - the paper's experiment figures (sweeps, cached in runs/sweep-cache) into docs/figures"
	@echo "make px4   - check that PX4 SITL, the XRCE agent and px4_msgs are installed (docs/PX4.md)"
	@echo "make run-px4 - a formation run on PX4 SITL (N=3, LT): take-off, run, landing, bag + judge report"
	@echo "make test-px4 - the PX4 SITL tests (test/px4; need PX4 installed)"
	@echo "make clean - remove build/, install/, runs/ (keeps .venv)"

setup:
	@launch_scripts/setup.sh

run: setup
	@launch_scripts/run_formation.sh $(RUN_ARGS)

test: setup
	@launch_scripts/run_tests.sh $(TEST_ARGS)

px4: setup
	@launch_scripts/check_px4.sh

run-px4: setup
	@launch_scripts/run_px4.sh $(RUN_ARGS)

test-px4: setup
	@FLYCAM_PX4_TESTS=1 launch_scripts/run_tests.sh test/px4 $(TEST_ARGS)

figures: setup
	@source launch_scripts/env.sh && python -m flycam_tools.figures --cache runs/sweep-cache --out docs/figures $(FIGURES_ARGS)

lint: setup
	@source launch_scripts/env.sh && ruff check src test launch_scripts benchmarks && mypy

clean:
	rm -rf build install runs log
