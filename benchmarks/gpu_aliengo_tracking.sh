#!/usr/bin/env bash
# CaT-PPO on the AlienGO tracking task (MJX) with GPU-sized batches, on an NVIDIA GPU:
#   bash benchmarks/gpu_aliengo_tracking.sh [MINUTES]      # from the repository root, on the GPU machine
# Writes runs/aliengo-tracking-gpu/ (checkpoints/; rerunning resumes it) and
# benchmarks/results/aliengo_tracking_gpu.json (+ plots/aliengo_tracking_gpu/learning_curve.png).
# The same script as the CPU run (benchmarks/aliengo_tracking.py), with 4096 envs and 98 304 env steps per
# training step (Brax's locomotion sizes). NOT RUN: no GPU was lent to the session that wrote it; the CPU curve
# is benchmarks/results/aliengo_tracking_cpu.json.
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES="${1:-120}"
[ -x .venv/bin/python ] || CACTO_CUDA=1 bash scripts/setup.sh
.venv/bin/python -c 'import jax; assert jax.default_backend() == "gpu", jax.devices(); print(jax.devices())'
.venv/bin/python -m benchmarks.aliengo_tracking --minutes "$MINUTES" --out runs/aliengo-tracking-gpu --resume \
  --num-envs 4096 --batch-size 1024 --num-minibatches 32 --unroll-length 24 --updates-per-batch 4 \
  --epoch-steps 5 --eval-every 2 --eval-envs 256 --no-progress \
  --results benchmarks/results/aliengo_tracking_gpu.json --plots benchmarks/results/plots/aliengo_tracking_gpu
