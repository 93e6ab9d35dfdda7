# coil_deploy: set-up, main job, tests, benchmarks. Everything runs in .venv (made here).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SCENARIO ?= config/r4a_deployment.yaml
RUN_DIR ?= runs/$(shell date +%Y%m%d-%H%M%S)
# DDS discovery never leaves this machine (design.md principles)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONUNBUFFERED := 1

.PHONY: venv demo simulate test bench faults golden colcon clean

venv: $(STAMP)
$(STAMP): requirements.txt src/coil_deploy/setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e src/coil_deploy
	touch $(STAMP)

# Main job: the default deployment through the node graph, recorded, with its report.
demo: venv
	$(PY) launch_scripts/bringup.py --scenario $(SCENARIO) --out $(RUN_DIR); \
	  rc=$$?; echo "outputs: $(RUN_DIR) (bag/, summary.json, report/)"; \
	  test $$rc -eq 0 -o $$rc -eq 3

# The same scenario in one process (no DDS).
simulate: venv
	$(PY) -m coil_deploy.simulate --scenario $(SCENARIO) --out $(RUN_DIR)

# Two lanes (test/lanes.py): the graph tests one after the other at normal priority, their
# timing tests last; every other test beside them under SCHED_IDLE. TEST_WORKERS=0 runs
# all in one process.
TEST_WORKERS ?= 2
test: venv
	$(PY) -m pytest test -q -p no:cacheprovider -n $(TEST_WORKERS) --dist loadgroup

bench: venv
	$(PY) bench/run_bench.py --out runs/bench/results.json

# A robustness study on Dask (issue 14); rerun with the same OUT to resume.
#   make study STUDY=config/studies/<name>.yaml [OUT=runs/studies/<name>] [WORKERS=n]
.PHONY: study
STUDY ?= config/studies/r4a_beta_sweep.yaml
OUT ?= runs/studies/$(basename $(notdir $(STUDY)))
study: venv
	$(PY) -m coil_deploy.study $(STUDY) --out $(OUT) $(if $(WORKERS),--workers $(WORKERS))

# Fault-detection latency over FAULT_RUNS runs of the fault, intruder and process-loss tests
# -> runs/faults/; here (COIL_DEPLOY_FAULT_LOG set) each latency is asserted against its
# target, and fault_table.py fails on a miss (`make test` allows slack for a loaded machine)
FAULT_RUNS ?= 3
FAULT_TESTS ?= test/test_faults.py test/test_foreign_writer.py test/test_process_loss.py
faults: venv
	mkdir -p runs/faults; rm -f runs/faults/measurements.jsonl
	for i in $$(seq $(FAULT_RUNS)); do \
	  COIL_DEPLOY_FAULT_LOG=$$PWD/runs/faults/measurements.jsonl \
	    $(PY) -m pytest $(FAULT_TESTS) -q -p no:cacheprovider || exit 1; done
	$(PY) bench/fault_table.py runs/faults/measurements.jsonl --out runs/faults/latency.json

golden: venv
	$(PY) test/make_golden.py

colcon: venv
	set +u; source $(VENV)/bin/activate; $(VENV)/bin/colcon build --base-paths src

clean:
	rm -rf build install log runs

# Soak (issue 12): SOAK_LOCKSTEP short R3-A lockstep and SOAK_REALTIME R4-A realtime runs (every
# other one with 1 mrad FBG noise), a bystander joining and leaving during each ->
# runs/soak/results.json; fails on any unexpected break. Not part of `make test`.
SOAK_LOCKSTEP ?= 100
SOAK_REALTIME ?= 5
# realtime R4-A on this 2-core machine needs SCHED_FIFO (README "Where the time goes")
SOAK_RT_PRIORITY ?= 50
.PHONY: soak
soak: venv
	$(PY) bench/soak.py --lockstep-runs $(SOAK_LOCKSTEP) --realtime-runs $(SOAK_REALTIME) \
	  --rt-priority $(SOAK_RT_PRIORITY) --out runs/soak
