# Two entry points (see README): `make signoff` runs the main job, `make test` the test suite.
# Both create .venv and install fuzzimp with its Python dependencies on first use; `make test`
# also makes sure the report tests' browser and PDF tools are there (Chromium, poppler).
# Nothing has to be installed by hand.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	@echo "== creating $(VENV) and installing fuzzimp with its Python dependencies (about a minute)"
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --disable-pip-version-check --upgrade pip
	$(VENV)/bin/python -m pip install --disable-pip-version-check --progress-bar on -e '.[test]'
	touch $(STAMP)

.PHONY: signoff test acceptance stability bench install test-tools
install: $(STAMP)

signoff: $(STAMP)
	$(VENV)/bin/fimp signoff --out runs/signoff

# The report tests open the HTML in headless Chromium and read the PDF with poppler's tools.
# Missing ones are installed with apt-get when this user may (root, or password-less sudo);
# otherwise the command to run is printed and make stops. tools/apt-get-waiting waits (saying so)
# while another apt-get or dpkg holds the package lock, instead of failing at once.
test-tools:
	@missing=""; \
	command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || missing="chromium"; \
	{ command -v pdftotext >/dev/null 2>&1 && command -v pdftoppm >/dev/null 2>&1; } || missing="$$missing poppler-utils"; \
	if [ -n "$$missing" ]; then \
	  echo "== the report tests need:$$missing; installing with apt-get"; \
	  if [ "$$(id -u)" = 0 ]; then sudo=""; \
	  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then sudo="sudo"; \
	  else echo "error: cannot install$$missing as this user; run: sudo apt-get install -y$$missing" >&2; exit 1; fi; \
	  if ! command -v apt-get >/dev/null 2>&1; then \
	    echo "error: no apt-get here; install$$missing with this system's package manager" >&2; exit 1; fi; \
	  $$sudo tools/apt-get-waiting update && $$sudo tools/apt-get-waiting install -y $$missing; \
	fi

test: $(STAMP) test-tools
	$(VENV)/bin/python -m pytest

# The acceptance runs: whole workflows as a user meets them (the README's tour command by command,
# the notebook, every field of a run folder replaced by a wrong type, a signoff and a verify killed at
# many moments), each several times the cost of a test that checks the same property once; CI runs
# them after `make test`.
acceptance: $(STAMP) test-tools
	$(VENV)/bin/python -m pytest -m acceptance

# CI stability check of every shipped design, each verified on its own spec as shipped (the fuzzy
# ones with their whole tolerance box proved, about a minute each) and its certificates re-checked
# with numpy alone, then each verification recomputed from its folder's own spec and design and compared
# (fimp verify --reproduce): verdict.json + junit.xml per design, exit 1 on a failed check or a difference.
stability: $(STAMP)
	$(VENV)/bin/fimp verify --design specs/default.design.json --out runs/stability
	$(VENV)/bin/fimp verify --spec specs/fuzzy.toml --design specs/fuzzy.design.json --out runs/stability-fuzzy
	$(VENV)/bin/fimp verify --spec specs/fuzzy_widths.toml --design specs/fuzzy_widths.design.json --out runs/stability-widths
	$(VENV)/bin/fimp certificate check runs/stability
	$(VENV)/bin/fimp certificate check runs/stability-fuzzy
	$(VENV)/bin/fimp certificate check runs/stability-widths
	$(VENV)/bin/fimp verify --reproduce runs/stability
	$(VENV)/bin/fimp verify --reproduce runs/stability-fuzzy
	$(VENV)/bin/fimp verify --reproduce runs/stability-widths

bench: $(STAMP)
	$(VENV)/bin/python -m pip install --quiet -e '.[bench]'
	$(VENV)/bin/python benchmarks/run_all.py
