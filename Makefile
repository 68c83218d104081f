# Two commands on a fresh machine: `make demo` (the main job) and `make test`.
# Each creates and fills .venv on first use from requirements.txt (the one place versions are pinned)
# and builds the node's messages (terrain_classifier_msgs) into it (tools/build_msgs.py).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: demo test lint format venv clean

MSGS := $(wildcard terrain_classifier_msgs/msg/*.msg) terrain_classifier_msgs/CMakeLists.txt terrain_classifier_msgs/package.xml

$(STAMP): requirements.txt requirements-runtime.txt requirements-ray.txt requirements-msgs.txt setup.py package.xml $(MSGS)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) tools/build_msgs.py
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m terrain_classifier.ros.demo --out $(OUT)/demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest -q

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
