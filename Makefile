# rotor_twin: developer and CI entry points. `make test` is what CI runs (.ci/run).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv run test test-slow bench clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps -e .
	touch $(STAMP)

# The main job: the twin (simulator and analysis nodes) on the default rig; Ctrl-C stops it.
run: venv
	$(VENV)/bin/rotor-twin up --support combined --speed-rpm 2000

# Fast suite (about 2 min on 2 cores); slow validation behind the `slow` marker: make test-slow
# (about 30 s; CI runs both).
test: venv
	$(PY) -m pytest -q -m "not slow" test

test-slow: venv
	$(PY) -m pytest -q -m slow test

bench: venv
	$(VENV)/bin/rotor-twin bench

clean:
	rm -rf $(VENV) build *.egg-info
