# Two entry points (see README): `make signoff` runs the main job, `make test` the test suite.
# Both create .venv and install the project on first use; nothing has to be installed by hand.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

.PHONY: signoff test stability bench install
install: $(STAMP)

signoff: $(STAMP)
	$(VENV)/bin/fimp signoff --out runs/signoff

test: $(STAMP)
	$(VENV)/bin/python -m pytest

# CI stability check of the shipped default design: verdict.json + junit.xml, exit 1 on a failed check.
stability: $(STAMP)
	$(VENV)/bin/fimp verify --design specs/default.design.json --out runs/stability

bench: $(STAMP)
	$(VENV)/bin/python -m pip install --quiet -e '.[bench]'
	$(VENV)/bin/python benchmarks/run_all.py
