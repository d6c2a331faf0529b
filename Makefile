# One-command setup, test and run.
# .venv holds the pinned dependencies of requirements.txt; the ros-jazzy-* wheels make it an
# ament prefix, the underlay. colcon builds ros2_ws (cf_msgs and the node packages) into the
# overlay ros2_ws/install (flags in ros2_ws/colcon_defaults.yaml); every recipe that runs the
# stack sources the overlay's setup.sh, which also sources the underlay's .venv/local_setup.sh.
PYTHON       ?= python3
VENV         := .venv
PY           := $(VENV)/bin/python
STAMP        := $(VENV)/.setup-complete
# the Docker image reuses these recipes on a system ROS 2 (see the Dockerfile)
VENV_ARGS    ?=
REQUIREMENTS ?= requirements.txt
UNDERLAY     ?=
WS           := ros2_ws
OVERLAY      := $(WS)/install/.build-complete
# every file and folder under ros2_ws/src, msgs_schema/ (behind the cf_msgs link) included:
# a changed, added or removed file rebuilds the overlay
WS_SOURCES   := $(shell find -L $(WS)/src -name __pycache__ -prune -o -print)
SOURCE       := . $(WS)/install/setup.sh &&
ROS2_TOOLS   ?= ../shared/ros2-tools
# make reproduce: runs side by side, each in its own process and ROS domain (both cores)
JOBS         ?= 2
# the runs make reproduce repeats through the ROS graph (the rest run in-process)
GRAPH_SUITES ?= closed_loop,perturbation
GRAPH_MODELS ?= idm,gipps,bcm,cfm,bcm_dlrl
# the recipes beyond the paper's (docs/reference/learning.md): their test suites
# (cf_harness.recipes.RECIPE_SUITES) with every classical model paper-default and tuned, and
# each learned cell trained under the recipe
RECIPES       ?= learnable dropout residual
RECIPE_AGENTS ?= bcm_dlrl,cfm_dlrl,bcm_dlrl_eq16,cfm_dlrl_eq17
RECIPE_MODELS ?= idm,gipps,bcm,cfm,idm (tuned),gipps (tuned),bcm (tuned),cfm (tuned),$(RECIPE_AGENTS)

.PHONY: setup ros2-tools lint test run reproduce recipes bench scene clean

setup: $(OVERLAY)

$(STAMP): $(REQUIREMENTS) pyproject.toml scripts/repair_wheel_cmake.py scripts/venv_local_setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV_ARGS) $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r $(REQUIREMENTS)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	# leftovers of the layout before the colcon overlay (cf_msgs and the node launchers were
	# installed into .venv itself): they would shadow the overlay's
	rm -rf $(VENV)/lib/cf_* $(VENV)/lib/libcf_msgs__* $(VENV)/include/cf_msgs $(VENV)/share/cf_* \
	    $(VENV)/share/ament_index/resource_index/*/cf_* $(VENV)/lib/python3*/site-packages/cf_msgs* \
	    $(VENV)/lib/python3*/site-packages/cf_ros_packages.pth build/cf_msgs
	$(PY) scripts/repair_wheel_cmake.py
	$(PY) scripts/venv_local_setup.py
	touch $(STAMP)

# configured against .venv (and UNDERLAY, if any) only, whatever the calling shell has sourced
$(OVERLAY): $(STAMP) $(WS_SOURCES)
	cd $(WS) && env AMENT_PREFIX_PATH="$(CURDIR)/$(VENV)$(if $(UNDERLAY),:$(UNDERLAY))" \
	    CMAKE_PREFIX_PATH="$(CURDIR)/$(VENV)$(if $(UNDERLAY),:$(UNDERLAY))" COLCON_PREFIX_PATH= \
	    PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(CURDIR)/$(VENV)/bin/colcon build
	touch $(OVERLAY)

# the ros2 command line and launch system for acceptance tests, when ../shared has them
ros2-tools: setup
	if [ -f $(ROS2_TOOLS)/install ]; then bash $(ROS2_TOOLS)/install $(VENV); \
	else echo "no $(ROS2_TOOLS)/install: the ros2 command line is not installed"; fi

# ruff's lint and mypy over the tree, as pyproject.toml sets them ([tool.ruff], [tool.mypy]:
# its files, strict on cf_core and policies); .pre-commit-config.yaml runs the same
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# the whole suite in TEST_WORKERS processes (pytest-xdist; each its own ROS domain, the
# slowest tests first), with the in-process coverage (pyproject.toml [tool.coverage]; the
# table in the log, runs/coverage.xml for tools). Three on the two cores: the graph tests
# wait on the wall clock for about a third of their time, which a third worker fills
# (docs/PERFORMANCE.md, "The test suite")
TEST_WORKERS ?= 3
test: setup
	$(SOURCE) $(PY) -m pytest -q -n $(TEST_WORKERS) --durations=30 --cov \
		--cov-report=term:skip-covered --cov-report=xml:runs/coverage.xml

# the tiers that start no graph and no other interpreter (pyproject.toml markers)
test-fast: setup
	$(SOURCE) $(PY) -m pytest -q -n $(TEST_WORKERS) -m "not graph and not cli"

bench: setup
	$(SOURCE) $(PY) scripts/bench.py
	$(SOURCE) $(PY) scripts/bench_markers.py
	$(SOURCE) $(PY) scripts/bench_training.py

run: setup
	rm -rf results/make-run
	$(SOURCE) $(PY) scripts/compare.py --scenario ring_ramps --out results/make-run

# the README's picture of the markers: a platoon of bcm with av_3 swapped to idm at 10 s,
# bagged with its markers and drawn as a 3D view (scripts/plot_scene.py)
SCENE_BAG := results/scene/platoon-swap
scene: setup
	rm -rf $(SCENE_BAG)
	$(SOURCE) $(PY) scripts/run.py --controller bcm -p scenario:=platoon --steps 300 \
	    --swap-at 10:av_3=idm --bag $(SCENE_BAG) --quiet
	$(SOURCE) $(PY) scripts/plot_scene.py $(SCENE_BAG) --step 250 --around av_3 --radius 60 \
	    --out docs/figures/scene/platoon_swap.png

# every test suite over its 5 test seeds in-process (every controller, every training seed);
# the first test seed of GRAPH_MODELS on GRAPH_SUITES again through the ROS graph, each
# checked against its in-process twin; then the docs' generated parts (RESULTS, QUALITY,
# CHECKPOINTS, the results block of docs/STATUS.md)
reproduce: setup
	rm -rf results/evaluation results/evaluation-graph
	$(SOURCE) $(PY) scripts/evaluate.py --suite all --direct --jobs $(JOBS) --out results/evaluation
	$(SOURCE) $(PY) scripts/evaluate.py --suite $(GRAPH_SUITES) --seeds 1 --models $(GRAPH_MODELS) \
	    --jobs $(JOBS) --out results/evaluation-graph
	$(SOURCE) $(PY) scripts/results_report.py --results results/evaluation \
	    --graph results/evaluation-graph --doc docs/RESULTS.md --readme docs/STATUS.md
	$(SOURCE) $(PY) scripts/quality_check.py --results results/evaluation --recipe paper \
	    --out docs/QUALITY.md
	for headway in $$($(PY) -c "from cf_core.vehicle_types import PROTOCOL_HEADWAYS_S as h; print(*h)"); do \
	    $(SOURCE) $(PY) scripts/follower_sensitivity.py --target-headway $$headway \
	        --doc docs/RESULTS.md || exit 1; done
	$(SOURCE) $(PY) scripts/checkpoint_report.py --out docs/CHECKPOINTS.md
	$(MAKE) --no-print-directory recipes

# the recipes' tables (results/<recipe>/) and their blocks of docs/QUALITY.md (make reproduce
# ends with it; RECIPES=dropout for one)
recipes: setup
	for recipe in $(RECIPES); do \
	    suites=$$($(PY) -c "from cf_harness.recipes import recipe_suites as s; print(s('$$recipe'))") \
	    && $(SOURCE) $(PY) scripts/evaluate.py --suite $$suites --direct \
	        --recipe $$recipe --models '$(RECIPE_MODELS)' --jobs $(JOBS) --out results/$$recipe \
	    && $(SOURCE) $(PY) scripts/quality_check.py --results results/$$recipe \
	        --agents $(RECIPE_AGENTS) --recipe $$recipe \
	        --out docs/QUALITY.md || exit 1; done

clean:
	rm -rf build $(VENV) $(WS)/build $(WS)/install $(WS)/log
