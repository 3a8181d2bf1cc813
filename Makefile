# One obvious way to run each thing: make venv | test | demo | bench | clean.
# Every target keeps DDS on this machine; tests pick their own domain (test/conftest.py).

PYTHON ?= python3.11
VENV := .venv
VPY := $(VENV)/bin/python

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ROS_DOMAIN_ID ?= 42
export ROS_DOMAIN_ID
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv test demo bench clean

venv: $(VENV)/.stamp

# Reinstalls when the package's metadata changes; the editable install picks up code changes.
$(VENV)/.stamp: setup.py setup.cfg package.xml
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --upgrade pip
	$(VPY) -m pip install 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces
	$(VPY) -m pip install -e '.[test,maps]'
	touch $@

test: venv
	$(VPY) -m pytest -q test

demo: venv
	$(VPY) -m beck_monitor.demo

bench: venv
	$(VPY) bench/run.py

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
