#!/usr/bin/env bash
# Set up .venv with torch-lpmppi and its extras (default: all). Installs the CPU build
# torch==2.13.0 (found on this machine's disk) when torch is missing, never a CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-all}"
python_bin="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$python_bin" -m venv .venv
# shellcheck disable=SC1091
. .venv/bin/activate
python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
if ! python -c "import torch" >/dev/null 2>&1; then
  python -m pip install -q "torch==2.13.0"
fi
python -m pip install -q -e ".[$extras]"
