# Two commands do all the set-up (see README.md):
#   make demo   - create/reuse .venv and run the main job on the embedded default
#   make test   - create/reuse .venv and run the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test venv bytecode bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -c constraints.txt torch==2.13.0
	$(BIN)/pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# An editable install leaves the sources uncompiled, and where PYTHONDONTWRITEBYTECODE is set
# every command would compile them again (about 30 ms of each start): compile what changed.
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q sgmorph cli schemas datasets

demo: bytecode
	$(BIN)/sgmorph quickstart

test: bytecode
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) sgmorph-store out
