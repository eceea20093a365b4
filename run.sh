#!/usr/bin/env bash
# Entry points that work on a fresh machine: the first call creates .venv and installs
# the project with its dev, cluster, torchrl and benchmarl extras. Usage: ./run.sh main | test | setup | <python args...>
set -euo pipefail
cd "$(dirname "$0")"
VENV=${VENV:-.venv}
# torch==2.13.0 is a CPU build on this machine's local disk; an unpinned torch would pull a
# multi-GB CUDA build. Set TORCH_SPEC to choose another (the package itself asks torch>=2.2).
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}

# The install is done once per pyproject.toml and TORCH_SPEC: a stamp in the venv records
# them, so a later call starts at once instead of importing torch, cvxpy and Ray to check.
STAMP="$VENV/.uav-uplink-installed"

setup() {
  if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
  fi
  wanted="$(sha256sum pyproject.toml | cut -d' ' -f1) $TORCH_SPEC"
  if [ "$(cat "$STAMP" 2>/dev/null)" != "$wanted" ]; then
    "$VENV/bin/pip" install --quiet --upgrade pip
    "$VENV/bin/pip" install --quiet "$TORCH_SPEC"
    # The extras (TorchRL among them) are installed with torch held where TORCH_SPEC put it.
    echo "$TORCH_SPEC" > "$VENV/torch-constraint.txt"
    "$VENV/bin/pip" install --quiet -c "$VENV/torch-constraint.txt" -e ".[dev,onboard,cluster,torchrl,benchmarl]"
    "$VENV/bin/python" -c "import cli, env, policies, marl, solvers, experiments, cvxpy, torch, ray"
    "$VENV/bin/python" -c "import torchrl, benchmarl, env.torchrl_env"
    echo "$wanted" > "$STAMP"
  fi
}

case "${1:-}" in
  setup) setup ;;
  main) shift; setup; exec "$VENV/bin/python" -m experiments.compare "$@" ;;
  test) shift; setup; exec "$VENV/bin/python" -m pytest "$@" ;;
  "") echo "usage: ./run.sh main | test | setup | <python args>" >&2; exit 2 ;;
  *) setup; exec "$VENV/bin/python" "$@" ;;
esac
