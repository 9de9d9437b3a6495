# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   ?= demo
WB     := $(BIN)/workbench

.PHONY: demo test test-core bench docs mutation clean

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

# two workers, one test file each (a file's fixtures are shared by its tests), the costliest
# files first (tests/conftest.py), after compiling the costliest numba kernels once, one group
# per core (tests/warm_kernels.py): 5.1 min on 2 cores with numba's cache warm, 5.9 min on a
# clean clone (2026-12-17)
test: $(STAMP)
	@# what pip does at install: with PYTHONDONTWRITEBYTECODE set, every `workbench` process a
	@# test spawns would compile the package's sources again (0.1 s of CPU each)
	$(BIN)/python -m compileall -q workbench
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=20

# The torch-free part of the suite in a venv without the `train` extra: how another Python is
# checked quickly (`make test-core PYTHON=python3.13`; 153 passed on 3.13.0, 2026-12-16)
# without the multi-GB CUDA build of torch that PyPI has for it (this machine's disk has a CPU
# build for 3.11 only). With that build, `make test PYTHON=python3.12 VENV=.venv-312` installs
# everything; the torch, ONNX and PIPython test files passed on 3.12.1 (81 tests, 2026-12-16).
# CI runs `make test` on 3.11.
CORE_VENV  ?= .venv-core-$(notdir $(PYTHON))
CORE_TESTS := tests/test_logs.py tests/test_logs_fuzz.py tests/test_logs_interop.py \
	tests/test_expm.py tests/test_excitation.py tests/test_metrics.py tests/test_kernel_reference.py \
	tests/test_presets_physics.py tests/test_datasets.py tests/test_import.py \
	tests/test_estimators.py tests/test_rig.py tests/test_analysis.py
test-core:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) (set PYTHON=...)"; exit 1; }
	test -x $(CORE_VENV)/bin/python || $(PYTHON) -m venv $(CORE_VENV)
	$(CORE_VENV)/bin/python -m pip install --quiet -e . pytest pytest-xdist pytest-timeout \
		hypothesis mcap-protobuf-support mpmath
	$(CORE_VENV)/bin/python -m pytest -q -n 2 --dist loadfile $(CORE_TESTS)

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
	rm -rf $(VENV) $(DEMO) .pytest_cache .venv-core-*
