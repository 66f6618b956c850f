#!/usr/bin/env bash
# Create (or update) the project's virtual environment .venv with the locked dependency set.
#   bash scripts/setup.sh          # CPU (the default)
#   CACTO_CUDA=1 bash scripts/setup.sh   # also jax's CUDA 12 plugin, for NVIDIA GPUs
# Uses uv (installed with pip if missing): the whole stack installs in under a minute, ~4 s with a warm cache.
set -euo pipefail
cd "$(dirname "$0")/.."
export UV_PYTHON_DOWNLOADS=never
PY=${PYTHON:-$(command -v python3.11 || command -v python3)}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  echo "cacto needs Python 3.11 (found $("$PY" --version)); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
if ! command -v uv >/dev/null 2>&1; then
  "$PY" -m pip install --quiet --user uv || "$PY" -m pip install --quiet uv
  export PATH="$HOME/.local/bin:$PATH"
fi
UV=$(command -v uv || echo "$PY -m uv")
[ -x .venv/bin/python ] || $UV venv --quiet -p "$PY" .venv
$UV pip install --quiet -p .venv/bin/python -r requirements.lock
$UV pip install --quiet -p .venv/bin/python --no-deps -e .
if [ "${CACTO_CUDA:-0}" = "1" ]; then
  $UV pip install --quiet -p .venv/bin/python -e '.[cuda]'
fi
echo "cacto: environment ready in .venv ($(.venv/bin/python -c 'import jax; print("jax", jax.__version__, jax.default_backend())' 2>/dev/null | tail -1))"
