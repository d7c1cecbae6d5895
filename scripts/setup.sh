#!/usr/bin/env bash
# Create .venv and install jedp under the exact pins of constraints.txt. torch comes first from PyTorch's CPU
# wheel index (JEDP_TORCH_INDEX overrides it), so that no dependency can pull a multi-GB CUDA build; where that
# index cannot be reached, pip's own configured index is used, with a line saying so.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_INDEX=${JEDP_TORCH_INDEX:-https://download.pytorch.org/whl/cpu}
"$PY" -m venv "$VENV"
PIP=("$VENV/bin/python" -m pip)
"${PIP[@]}" install --quiet --upgrade pip
if "$VENV/bin/python" -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=10)' "$TORCH_INDEX/" 2>/dev/null; then
  "${PIP[@]}" install --quiet --index-url "$TORCH_INDEX" -c constraints.txt torch
else
  echo "setup.sh: PyTorch's CPU wheel index ($TORCH_INDEX) cannot be reached; installing torch from pip's configured" \
    "index (on a stock Linux its wheel bundles CUDA; set JEDP_TORCH_INDEX to a reachable CPU index to avoid that)" >&2
  "${PIP[@]}" install --quiet -c constraints.txt torch
fi
"${PIP[@]}" install --quiet -c constraints.txt -e ".[dev,ray,docs]"
"$VENV/bin/python" -c "import torch, mujoco, jedp; print('jedp', jedp.__version__, '| mujoco', mujoco.__version__, '| torch', torch.__version__)"
