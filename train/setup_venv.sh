#!/usr/bin/env bash
# Makes the training environment once and reuses it (`tools/venv train`; the venv lives in
# ${EEPNET_VENV:-~/.cache/eepnet-rs/train-venv}, outside the clone) and links train/.venv to it.
# torch comes from the package registry; its Linux wheel pulls the CUDA runtime packages (a few
# GB, unused on a CPU machine, but torch will not import without them).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
py="$("$here/../tools/venv" train)"
if [[ ! -e "$here/.venv" || -L "$here/.venv" ]]; then
    ln -sfn "$(dirname "$(dirname "$py")")" "$here/.venv"
fi
