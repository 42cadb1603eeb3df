#!/usr/bin/env bash
# The prepared GPU check (benchmarks/gpu_check.py): one command, under 10 minutes on one GPU. Without a CUDA
# device it says so in one line and exits 0. Uses .venv when present (scripts/setup_env.sh), else the python3 on
# the PATH with this checkout importable (a GPU machine without network access to install into).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
if [ ! -x "$PY" ]; then
  PY=python3
  export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
export HF_HUB_OFFLINE=1 MUJOCO_GL=egl
exec "$PY" benchmarks/gpu_check.py "$@"
