#!/usr/bin/env bash
# Create (or reuse) the virtual environment .venv and install warpdem with its test extra.
# Needs only Python >= 3.11 with pip and venv; MPI comes from the mpich wheel.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[test]'
