#!/usr/bin/env bash
# Optional: a separate venv (.venv-bench) with PyTorch for the same-run comparison in
# `cargo bench -p liayn_core --bench iteration`. PyPI's Linux torch wheel pulls the CUDA
# runtime packages (several GB) even for CPU use; that is why it is not part of setup.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv-bench/bin/python ] || python3 -m venv .venv-bench
.venv-bench/bin/python -c 'import torch' 2>/dev/null || .venv-bench/bin/python -m pip install -q torch==2.15.0 numpy
.venv-bench/bin/python -c 'import torch; print("torch", torch.__version__)'
