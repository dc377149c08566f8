#!/usr/bin/env bash
# Install (or reuse) the environment, then run the whole default test suite (serial and MPI).
# pytest's exit code is returned as is: "no tests collected" (5) is a failure too.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
.venv/bin/ruff check warpdem tests mpi scripts
exec .venv/bin/python -m pytest -q "$@"
