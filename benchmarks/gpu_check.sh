#!/usr/bin/env bash
# GPU check for a lent accelerator (< 5 minutes): tiny-fixture parity in fp32 / bf16, 512 FPS
# without / with all priors (bf16) and the memory planner against the CUDA peak. Uses the project's .venv when it exists, else the python on PATH
# (which must have a CUDA build of torch 2.13 and this package installed: pip install -e .).
#   benchmarks/gpu_check.sh            # prints a report, writes benchmarks/results/gpu_check.json
set -euo pipefail
cd "$(dirname "$0")/.."
PY=python3
if [ -x .venv/bin/python ]; then PY=.venv/bin/python; fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
exec timeout 290 "$PY" benchmarks/gpu_check.py "$@"
