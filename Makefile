# twip-codegen: the two commands a newcomer needs are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Debian packages the tests need: the ARM cross-compiler, its C library, and QEMU.
APT_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup tools derive check-generated test test-full lint demo readme docs bench mutation clean

setup: $(STAMP)

# pyproject.toml has compatible ranges; constraints.txt the exact versions CI and the drift test use
# (PIP_CONSTRAINT also pins the build backend in pip's isolated build).
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	PIP_CONSTRAINT=$(CURDIR)/constraints.txt $(PY) -m pip install --quiet -e '.[dev]'
	touch $@

# Installs the cross-compiler and QEMU when missing (Debian/Ubuntu).
tools:
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
	  echo "installing $(APT_PACKAGES)"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(APT_PACKAGES) >/dev/null; \
	fi

# Regenerate everything under generated/ (SymPy derivation, CasADi code generation).
derive: setup
	$(PY) -m derive

check-generated: setup
	$(PY) -m derive --check

# Tests run on every core (pytest-xdist), test by test, except that the tests sharing an expensive
# module fixture (the wheel install, the report, the firmware bundles) stay on one worker and start
# first (tests/conftest.py); the firmware tests under QEMU sample the controller x precision matrix.
PYTEST_XDIST := -n auto --dist loadgroup --no-loadscope-reorder
test: setup tools
	$(VENV)/bin/ruff check derive twip_codegen tests bench examples _build tools
	$(PY) -m pytest -q $(PYTEST_XDIST)

# The same with the whole controller x precision matrix under QEMU (TWIP_FULL_MATRIX=1).
test-full: setup tools
	$(VENV)/bin/ruff check derive twip_codegen tests bench examples _build tools
	TWIP_FULL_MATRIX=1 $(PY) -m pytest -q $(PYTEST_XDIST)

lint: setup
	$(VENV)/bin/ruff check derive twip_codegen tests bench examples _build tools

# The main job: the paper's comparison (Table II, figures, errata) on the default robot, into out/;
# then the docs pages' report blocks (Results, Driving, Sensor level) are rewritten from
# out/report.md (tools/readme_report.py).
demo: setup
	$(VENV)/bin/twip report --robot nxtway-gs --out out
	$(PY) tools/readme_report.py out/report.md .

# The generated blocks of the README and the docs pages from the commands that compute them
# (tools/readme_blocks.py): the 1000-sample study, the Caltech report and the timed runs included
# (minutes); written at once or not at all. make demo writes the report's blocks, make bench the
# benchmark section of docs/benchmarks.md.
readme: setup
	$(PY) tools/readme_blocks.py

# The documentation site (Sphinx: the pages of docs/, the API reference, the example gallery run
# now) into docs/_site/; warnings are errors (tests/test_docs.py builds it the same way).
docs: setup
	$(PY) -m sphinx -W --keep-going -b html -q docs docs/_site

# Speed against what users would write instead; writes bench/results.json and bench/results.md.
bench: setup
	$(PY) bench/run.py

# Mutation score: each mutant of tests/mutation/mutants.toml alone on a copy of the committed
# tree, against the tests that should catch it; prints the score per module and writes
# mutation.json. MODULE=path (a file, a dotted name or a folder; several separated by spaces)
# runs the mutants of those modules only: make mutation MODULE=twip_codegen/sim/sensors.py
mutation: setup tools
	$(PY) tests/mutation/run.py --out mutation.json $(if $(MODULE),--module $(MODULE))

clean:
	rm -rf $(VENV) out .pytest_cache build dist *.egg-info docs/_site docs/api docs/auto_examples
