#!/usr/bin/env bash
# The AlienGO planner's CACTO-BIC run of the paper (750 000 updates) on an NVIDIA GPU, then its evaluation:
#   bash benchmarks/gpu_aliengo_planner.sh            # from the repository root, on the GPU machine
# Writes runs/aliengo-v0-gpu/ and benchmarks/results/aliengo_planner_gpu.json (+ plots/aliengo_planner_gpu/).
# The same commands as the CPU run of docs/aliengo.md ("The step planner"), with the paper's full budget.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || CACTO_CUDA=1 bash scripts/setup.sh
.venv/bin/python -c 'import jax; assert jax.default_backend() == "gpu", jax.devices(); print(jax.devices())'
.venv/bin/cacto train CactoAlienGoPlanner-v0 --updates 750000 --out runs/aliengo-v0-gpu --resume --no-progress
.venv/bin/python -m benchmarks.aliengo_planner --run runs/aliengo-v0-gpu --no-progress \
  --out benchmarks/results/aliengo_planner_gpu.json --plots benchmarks/results/plots/aliengo_planner_gpu
