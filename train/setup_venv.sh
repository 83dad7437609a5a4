#!/usr/bin/env bash
# Creates the training environment once and reuses it when present: the venv lives in
# ${EEPNET_VENV:-~/.cache/eepnet-rs/train-venv} (outside the clone, so a fresh clone on a warm
# machine reuses it, as .ci/run reuses its target dir) and train/.venv links to it.
# torch comes from the package registry; its Linux wheel pulls the CUDA runtime packages (a few
# GB, unused on a CPU machine, but torch will not import without them).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${EEPNET_VENV:-$HOME/.cache/eepnet-rs/train-venv}"
req="$here/requirements.txt"
stamp="$venv/.eepnet-ready"
if ! { [[ -f "$stamp" ]] && cmp -s "$req" "$stamp"; }; then
    mkdir -p "$(dirname "$venv")"
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --upgrade pip
    "$venv/bin/pip" install --quiet -r "$req"
    cp "$req" "$stamp"
    echo "training environment ready in $venv: $("$venv/bin/python" -c 'import torch; print("torch", torch.__version__)')"
fi
if [[ ! -e "$here/.venv" || -L "$here/.venv" ]]; then
    ln -sfn "$venv" "$here/.venv"
fi
