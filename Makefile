# dimopt_ros: all set-up on a fresh machine goes through these targets.
#   make demo   - set up, then run one optimisation through the ROS graph, recorded to MCAP
#   make test   - set up, then run the tests
# Set-up is idempotent: stamps in .venv/ make a second run rebuild nothing.

PYTHON ?= python3
VENV ?= .venv
VENV_ABS := $(abspath $(VENV))
PY := $(VENV_ABS)/bin/python
BUILD := build
STAMPS := $(VENV_ABS)/.dimopt
MSG_SOURCES := $(wildcard msg_defs/msg/*.msg) $(wildcard msg_defs/action/*.action) msg_defs/CMakeLists.txt msg_defs/package.xml
ROS_ENV := AMENT_PREFIX_PATH=$(VENV_ABS) CMAKE_PREFIX_PATH=$(VENV_ABS) PATH=$(VENV_ABS)/bin:$$PATH
GENERATOR := $(if $(shell command -v ninja 2>/dev/null),-G Ninja,)

.PHONY: setup demo test lint bench check-tools clean examples gallery

setup: $(STAMPS)/package

check-tools:
	@$(PYTHON) dimopt_ros/devtools/check_tools.py

$(STAMPS)/deps: config/requirements.txt config/constraints.txt
	@$(PYTHON) dimopt_ros/devtools/check_tools.py
	@echo '== creating $(VENV) and installing pinned packages (about a minute)'
	test -x $(PY) || $(PYTHON) -m venv $(VENV_ABS)
	$(PY) -m pip install --quiet --disable-pip-version-check \
	    -r config/requirements.txt -c config/constraints.txt
	$(PY) dimopt_ros/devtools/repair_cmake.py
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/msgs: $(STAMPS)/deps $(MSG_SOURCES)
	@echo '== building the interface package dimopt_msgs into $(VENV)'
	@mkdir -p $(BUILD)
	$(ROS_ENV) cmake -S msg_defs -B $(BUILD)/dimopt_msgs $(GENERATOR) \
	    -DCMAKE_INSTALL_PREFIX=$(VENV_ABS) -DPython3_EXECUTABLE=$(PY) \
	    -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > $(BUILD)/dimopt_msgs.log 2>&1 \
	    || { tail -40 $(BUILD)/dimopt_msgs.log; exit 1; }
	$(ROS_ENV) cmake --build $(BUILD)/dimopt_msgs --target install -j 2 \
	    >> $(BUILD)/dimopt_msgs.log 2>&1 || { tail -40 $(BUILD)/dimopt_msgs.log; exit 1; }
	@touch $@

$(STAMPS)/package: $(STAMPS)/msgs setup.py setup.cfg package.xml resource/dimopt_ros
	@echo '== installing dimopt_ros (editable) into $(VENV)'
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps \
	    --no-build-isolation -e .
	$(PY) dimopt_ros/devtools/finish_install.py
	@echo '== type-checking once (mypy keeps its cache: make test then checks what changed)'
	-$(PY) -m mypy dimopt_ros > /dev/null
	@touch $@

# --dist loadscope: a module's tests on one worker, so that its module fixtures (a shared
# loop of node processes, a recorded run) start once, not once per worker; three workers on
# two cores: the tests wait on node processes and DDS for a fifth of their time (measured:
# 118 s against 132 s with two)
test: setup
	$(PY) -m flake8 dimopt_ros tests bench launch setup.py
	$(PY) -m mypy dimopt_ros
	$(PY) -m pytest -q -n 3 --dist loadscope tests

lint: setup
	$(PY) -m flake8 dimopt_ros tests bench launch setup.py
	$(PY) -m mypy dimopt_ros

# discovery stays on this machine unless the caller says otherwise
DISCOVERY := ROS_AUTOMATIC_DISCOVERY_RANGE=$${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}

demo: setup
	$(DISCOVERY) $(VENV_ABS)/bin/dimopt run --start 1.5 0 1 --goal 1.5 1 1 --duration 1 \
	    --samples 101

bench: setup
	$(PY) bench/bench_core.py
	$(PY) bench/bench_search.py
	$(DISCOVERY) $(PY) bench/bench_graph.py
	$(DISCOVERY) $(PY) bench/bench_scaling.py
	$(DISCOVERY) $(PY) bench/bench_study.py

clean:
	rm -rf $(BUILD) $(VENV)

# the example recordings in bags/examples (the README and the tests use them)
EXAMPLE := $(VENV_ABS)/bin/dimopt run --start 1.5 0 1 --goal 1.5 1 1 --duration 1 --samples 41 \
    --bag-dir bags/examples --json
examples: setup
	rm -f bags/examples/paper_no_gravity.mcap bags/examples/paper_gravity.mcap
	$(DISCOVERY) $(EXAMPLE) --gravity 0 --run-id paper_no_gravity > build/example0.json
	$(DISCOVERY) $(EXAMPLE) --gravity 9.81 --run-id paper_gravity > build/example1.json

# the README's gallery: figures of a committed recording and of the full paper study
gallery: setup
	$(VENV_ABS)/bin/dimopt sweep --out build/study-paper > build/study-paper.txt
	$(VENV_ABS)/bin/dimopt report build/study-paper
	$(VENV_ABS)/bin/dimopt plot bags/examples/paper_gravity.mcap --out build/gallery-run
	mkdir -p bags/examples/gallery
	cp build/study-paper/figures/directions.png build/study-paper/figures/tables.png \
	    build/study-paper/figures/objective_map.png build/study-paper/figures/torques.png \
	    build/gallery-run/convergence.png build/gallery-run/arm.png bags/examples/gallery/
