# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   ?= demo
WB     := $(BIN)/workbench

.PHONY: demo test bench docs mutation clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) (set PYTHON=...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	@# the distribution was once named "workbench" (another project's name on PyPI): a venv
	@# made then holds both, and importlib.metadata would name the old one
	$(BIN)/python -m pip uninstall --quiet --yes workbench 2>/dev/null || true
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job on the built-in simulator, pipelines/quickstart.toml: grows with each capability.
# A second `make demo` reuses every stage whose inputs are unchanged.
demo: $(STAMP)
	$(WB) run pipelines/quickstart.toml --workspace $(DEMO)
	@echo "watch the two trials in a browser, offline (served on 127.0.0.1 until Ctrl-C; docs/viz.md):"
	@echo "  $(WB) view runs/pid50.mcap runs/nmpc50.mcap --web --workspace $(DEMO)"

# two workers, one test file each (a file's fixtures are shared by its tests): 5 min, not 8
test: $(STAMP)
	@# what pip does at install: with PYTHONDONTWRITEBYTECODE set, every `workbench` process a
	@# test spawns would compile the package's sources again (0.1 s of CPU each)
	$(BIN)/python -m compileall -q workbench
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=20

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# the API reference from the docstrings (docs/api.md is the guide): docs/reference/index.html
docs: $(STAMP)
	$(BIN)/python -m pdoc --docformat numpy -o docs/reference workbench.api workbench.estimators \
		workbench.logs workbench.datasets workbench.models.narmax workbench.trials workbench.errors

# deliberate breakages of the package, each in a temporary copy: does the suite catch them?
# (not part of `make test`: minutes; tools/mutation_smoke.py --list names them)
mutation: $(STAMP)
	$(BIN)/python tools/mutation_smoke.py

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache
