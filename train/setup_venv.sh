#!/usr/bin/env bash
# Creates train/.venv with PyTorch and the ONNX tools, once; reuses it when present.
# torch comes from the package registry (its Linux wheel pulls the CUDA runtime packages,
# a few GB; they are unused on a CPU machine but torch will not import without them).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="$here/.venv"
stamp="$venv/.eepnet-ready"
req="$here/requirements.txt"
if [[ -f "$stamp" ]] && cmp -s "$req" "$stamp"; then
    exit 0
fi
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --upgrade pip
"$venv/bin/pip" install --quiet -r "$req"
cp "$req" "$stamp"
echo "train/.venv ready: $("$venv/bin/python" -c 'import torch; print("torch", torch.__version__)')"
