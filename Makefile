# make demo: set up .venv on first use, then run the main job.
# make test: set up .venv (with test extras) on first use, then run the tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.qpik-installed

.PHONY: demo test bench fuzz mutate setup clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(PY) -m qpik demo

test: $(STAMP)
	$(PY) -m qpik.warm_up  # compile the kernels once, not in every test worker at once
	$(PY) -m pytest -q -n 2 --dist loadgroup

bench: $(STAMP)
	$(PY) -m pip install -q -e '.[bench]' || echo "some benchmark peers could not be installed; they will be skipped"
	$(PY) benchmarks/run_all.py

fuzz: $(STAMP)  # hostile streams, 10^6 ticks per robot (minutes; not part of CI)
	$(PY) benchmarks/fuzz.py --ticks 1000000
	$(PY) benchmarks/fuzz.py --obstacles --ticks 500000
	$(PY) benchmarks/stamped_fuzz.py

mutate: $(STAMP)  # planted faults against the tests (minutes; not part of CI)
	$(PY) benchmarks/mutations.py

clean:
	rm -rf $(VENV) demo-output bench-output
