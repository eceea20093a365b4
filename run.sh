#!/usr/bin/env bash
# Entry points that work on a fresh machine: the first call creates .venv and installs
# the project with its dev extra. Usage: ./run.sh main | test | setup | <python args...>
set -euo pipefail
cd "$(dirname "$0")"
VENV=${VENV:-.venv}
# torch==2.13.0 is a CPU build on this machine's local disk; an unpinned torch would pull a
# multi-GB CUDA build. Set TORCH_SPEC to choose another (the package itself asks torch>=2.2).
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

setup() {
  if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
  fi
  if ! "$VENV/bin/python" -c "import cli, env, policies, marl, solvers, experiments, pytest, cvxpy, torch, ray" 2>/dev/null; then
    "$VENV/bin/pip" install --quiet --upgrade pip
    "$VENV/bin/pip" install --quiet "$TORCH_SPEC"
    "$VENV/bin/pip" install --quiet -e ".[dev,cluster]"
  fi
}

case "${1:-}" in
  setup) setup ;;
  main) shift; setup; exec "$VENV/bin/python" -m experiments.compare "$@" ;;
  test) shift; setup; exec "$VENV/bin/python" -m pytest "$@" ;;
  "") echo "usage: ./run.sh main | test | setup | <python args>" >&2; exit 2 ;;
  *) setup; exec "$VENV/bin/python" "$@" ;;
esac
