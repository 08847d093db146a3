# One-command entry points. Each target sets up what it needs, so any of them works first
# on a fresh clone. VENV may be overridden (CI uses its own).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv demo test test-fast lint colcon-check bench clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt setup.py package.xml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip 'setuptools>=68,<80' wheel
	$(PY) -m pip install -q -r requirements-dev.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: venv
	$(VENV)/bin/train-rough demo --out demo_out

test: venv
	$(PY) -m pytest -q test

# The fast subset (< 60 s on 2 cores): no test marked slow, and not the files of end-to-end
# runs over simulated scenarios or real DDS.
SLOW_FILES := test_defects test_estimation test_live test_node test_record
test-fast: venv
	$(PY) -m pytest -q -m 'not slow' $(SLOW_FILES:%=--ignore=test/%.py) test

lint: venv
	$(PY) -m pytest -q test/test_lint.py

colcon-check: venv
	VENV=$(VENV) bash scripts/colcon_check.sh

bench: venv
	$(PY) scripts/bench_simulator.py

clean:
	rm -rf $(VENV) build install log demo_out *.egg-info
