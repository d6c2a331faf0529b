# One-command setup, test and run. Everything lives in .venv (also the ament prefix).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.setup-complete

.PHONY: setup test run reproduce bench clean

setup: $(STAMP)

$(STAMP): requirements.txt pyproject.toml scripts/build_msgs.py scripts/build_ros_packages.py \
          $(wildcard msgs_schema/* msgs_schema/msg/* ros2_ws/src/*/setup.py ros2_ws/src/*/package.xml ros2_ws/src/cf_bringup/config/* ros2_ws/src/cf_bringup/launch/*)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) scripts/build_msgs.py
	$(PY) scripts/build_ros_packages.py
	touch $(STAMP)

test: setup
	$(PY) -m pytest -q

bench: setup
	$(PY) scripts/bench.py

run: setup
	rm -rf results/make-run
	$(PY) scripts/compare.py --scenario ring_ramps --out results/make-run

reproduce: setup
	rm -rf results/evaluation
	$(PY) scripts/evaluate.py --suite all --out results/evaluation
	$(PY) scripts/results_report.py --results results/evaluation --doc docs/RESULTS.md

clean:
	rm -rf build $(VENV)
