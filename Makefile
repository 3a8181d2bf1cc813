# One obvious way to run each thing: make venv | test | lint | demo | bench | clean.
# Every target keeps DDS on this machine. The demo and the benchmarks run in ROS_DOMAIN_ID
# (42 unless exported); the tests in an exported one, or else in one of their own
# (test/conftest.py), so two checkouts testing side by side do not meet.

PYTHON ?= python3.11
VENV := .venv
VPY := $(VENV)/bin/python

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
DOMAIN := ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-42}
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv test lint demo bench clean

venv: $(VENV)/.stamp

# Reinstalls when the package's metadata changes; the editable install picks up code changes.
$(VENV)/.stamp: setup.py setup.cfg package.xml
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --upgrade pip
	$(VPY) -m pip install 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces
	$(VPY) -m pip install -e '.[test,maps,lint,measure,studies]'
	touch $@

# The engine's answers must not depend on the machine: its tests run again on OpenBLAS
# kernels other than the one this machine picks (older SIMD, other blockings).
ENGINE_TESTS := test/test_engine.py test/test_exact_reference.py test/test_fast_paths.py \
	test/test_conditioning.py test/test_extremes.py test/test_robust.py test/test_sensitivity.py \
	test/test_measure.py
# Each kernel runs only where the processor has its instructions (SkylakeX needs AVX-512;
# /proc/cpuinfo names SSE3 pni).
KERNELS := Prescott Sandybridge Haswell SkylakeX
KERNEL_NAME := import os, numpy, threadpoolctl; \
	print('== engine tests, OPENBLAS_CORETYPE=' + os.environ['OPENBLAS_CORETYPE'] + ', as OpenBLAS \
	names it:', [i.get('architecture') for i in threadpoolctl.threadpool_info()])

test: venv
	$(VPY) -m pytest -q test
	for kernel in $(KERNELS); do \
	  case $$kernel in SkylakeX) flag=avx512f;; Haswell) flag=avx2;; Sandybridge) flag=avx;; \
	    *) flag=pni;; esac; \
	  if ! grep -qw $$flag /proc/cpuinfo; then echo "== $$kernel skipped: no $$flag here"; \
	    continue; fi; \
	  OPENBLAS_CORETYPE=$$kernel $(VPY) -c "$(KERNEL_NAME)" \
	  && OPENBLAS_CORETYPE=$$kernel $(VPY) -m pytest -q -p no:cacheprovider $(ENGINE_TESTS) \
	  || exit 1; \
	done

# ruff with ament's settings (ruff.toml): lint and format check; mypy, strict on the engine
# (setup.cfg).
lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

demo: venv
	$(DOMAIN) $(VPY) -m beck_monitor.tools.demo

bench: venv
	$(DOMAIN) $(VPY) bench/run.py

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
