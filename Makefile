# Two entry points (see README): `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

$(STAMP): pyproject.toml requirements/constraints.txt tests/plugins/gcut3r_gravity/pyproject.toml tests/plugins/gcut3r_lidar/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first and exactly: this picks the local CPU wheel, and nothing later pulls a CUDA build
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -c requirements/constraints.txt -e ".[dev]"
	# the example out-of-tree modality plugins that the tests discover through their entry points
	$(BIN)/python -m pip install -q --no-deps -e tests/plugins/gcut3r_gravity -e tests/plugins/gcut3r_lidar
	touch $(STAMP)

.PHONY: setup demo test test-slow lint format bench
setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/gcut3r demo

test: $(STAMP)
	tests/viewer/ensure-chromium.sh
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -m "not slow"

# multi-process tests (2-process DDP, a killed and resumed run, toy ablations): .ci/run runs them after `make test`
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

# the CPU benchmark suite behind docs/performance.md (~40 min on 2 cores)
bench: $(STAMP)
	$(BIN)/python benchmarks/bench_forward.py --presets cut3r_224_linear --views 2 --threads 1 2 --priors cut3r none K P D KPD --repeats 3
	$(BIN)/python benchmarks/bench_forward.py --presets cut3r_512_dpt --views 2 --threads 2 --priors cut3r none K P D KPD --repeats 2 --json benchmarks/results/bench_forward_512.json
	$(BIN)/python benchmarks/bench_train.py
	$(BIN)/python benchmarks/bench_train.py --preset cut3r_tiny_dpt --size 64x96 --views 4 --batch 4 --freeze none --threads 1 2 --head-batch 1 64 --variants KPD --json benchmarks/results/bench_train_tiny.json
	$(BIN)/python benchmarks/bench_memory.py --presets cut3r_tiny_dpt --threads 1
	$(BIN)/python benchmarks/bench_memory.py --presets cut3r_224_linear --threads 2 --amp bf16 --json benchmarks/results/bench_memory_224.json
	$(BIN)/python benchmarks/bench_ddp.py
	$(BIN)/python benchmarks/bench_loader.py
