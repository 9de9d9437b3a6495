# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   ?= demo
WB     := $(BIN)/workbench

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) (set PYTHON=...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job on the built-in simulator: grows with each capability.
demo: $(STAMP) $(DEMO)/runs/multisine.mcap $(DEMO)/models/narmax/model.json
	$(WB) logs info --workspace $(DEMO) runs/multisine.mcap
	$(WB) datasets verify --workspace $(DEMO) p753-demo
	$(WB) evaluate --workspace $(DEMO) models/narmax --dataset p753-demo --split test
	$(WB) trial --workspace $(DEMO) --plant p753 --controller pid --model models/narmax \
	    --reference sine --frequency 50 --amplitude 4 --offset 4 --duration 0.5 --seed 2 \
	    --out runs/pid50.mcap --force
	$(WB) trial --workspace $(DEMO) --plant p753 --controller nmpc --model models/narmax \
	    --reference sine --frequency 50 --amplitude 4 --offset 4 --duration 0.5 --seed 2 \
	    --out runs/nmpc50.mcap --force
	$(WB) metrics --workspace $(DEMO) runs/pid50.mcap runs/nmpc50.mcap
	$(WB) view --workspace $(DEMO) runs/pid50.mcap runs/nmpc50.mcap --save runs/demo.rrd

# made once each: a second `make demo` reuses the log, the dataset version and the model
$(DEMO)/models/narmax/model.json: $(DEMO)/runs/multisine.mcap | $(STAMP)
	$(WB) datasets create --workspace $(DEMO) p753-demo --from runs/multisine.mcap
	$(WB) train narmax --workspace $(DEMO) --dataset p753-demo --out models/narmax --force

$(DEMO)/runs/multisine.mcap: | $(STAMP)
	$(WB) acquire --workspace $(DEMO) --plant p753 --excitation multisine --band 1:200 \
	    --duration 10 --rate 10000 --seed 1 --out runs/multisine.mcap --force

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache
