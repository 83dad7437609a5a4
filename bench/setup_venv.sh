#!/usr/bin/env bash
# Creates (once) the Python environment the comparison benchmarks under bench/ use:
# OpenCV, NumPy and PyWavelets from PyPI. Reused when present.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${EEPNET_BENCH_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import cv2, numpy, pywt" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check \
        "numpy>=1.26,<3" "opencv-python-headless>=4.8" "PyWavelets>=1.5"
fi
echo "$venv/bin/python"
