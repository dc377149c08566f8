#!/usr/bin/env bash
# Install (or reuse) the environment, then run the whole test suite (serial and MPI), what CI
# runs; with --fast first, only the unit tests and closed forms (the tests not marked
# integration: under 2 minutes on 2 cores). Other arguments go to pytest.
# pytest's exit code is returned as is: "no tests collected" (5) is a failure too.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
.venv/bin/ruff check warpdem tests mpi scripts examples
if [ "${1:-}" = "--fast" ]; then
  shift
  exec .venv/bin/python -m pytest -q -m "not integration" "$@"
fi
exec .venv/bin/python -m pytest -q "$@"
