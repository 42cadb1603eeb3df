#!/usr/bin/env bash
# Make .venv with Python >= 3.12 (pyenv's installed versions first, then the PATH) and install the project
# with its dev extras. Safe to rerun: an existing .venv of the right version is reused.
set -euo pipefail
cd "$(dirname "$0")/.."

is_312_plus() { "$@" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; }

find_python() {
  if command -v pyenv >/dev/null 2>&1; then
    local root v
    root=$(pyenv root)
    # Prefer 3.12 (what LeRobot 0.6.1 is tested with), then newer.
    for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.1[2-9](\.[0-9]+)?$' | sort -t. -k2,2n -k3,3nr); do
      if is_312_plus "$root/versions/$v/bin/python3"; then echo "$root/versions/$v/bin/python3"; return 0; fi
    done
  fi
  local c
  for c in python3.12 python3.13 python3.14 python3; do
    if command -v "$c" >/dev/null 2>&1 && is_312_plus "$c"; then command -v "$c"; return 0; fi
  done
  return 1
}

if [ -x .venv/bin/python ] && is_312_plus .venv/bin/python; then
  PY=.venv/bin/python
else
  if ! BASE=$(find_python); then
    echo "error: Python >= 3.12 not found (looked in pyenv's versions and for python3.12/3.13/3.14/python3 on PATH)." >&2
    echo "       Install Python 3.12 (e.g. 'pyenv install 3.12') and rerun." >&2
    exit 1
  fi
  echo "creating .venv with $BASE ($("$BASE" --version))"
  rm -rf .venv
  "$BASE" -m venv .venv
  PY=.venv/bin/python
fi

# FFmpeg's shared libraries let LeRobot's video decoder (torchcodec) load instead of warning on every dataset
# load; best effort, only as root with apt (Debian 12 names first, then Debian 13's).
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && ! ldconfig -p 2>/dev/null | grep -q libavformat; then
  apt-get install -y -qq libavutil57 libavcodec59 libavformat59 libavdevice59 >/dev/null 2>&1 ||
    apt-get install -y -qq libavutil59 libavcodec61 libavformat61 libavdevice61 >/dev/null 2>&1 ||
    echo "note: FFmpeg libraries not installed; LeRobot will print a torchcodec warning when loading datasets" >&2
fi

"$PY" -m pip install --quiet --upgrade pip
"$PY" -m pip install --quiet -e '.[dev]'

# franka-sim (the Franka protocol peer the real-robot tests drive) pins numpy 1.26 and MuJoCo < 3.3, so it gets
# its own environment next to .venv (lerobot_avoid_everything.real.sim_peer looks there).
if ! .venv-franka-sim/bin/python -c 'import franka_sim' >/dev/null 2>&1; then
  rm -rf .venv-franka-sim
  "$PY" -m venv .venv-franka-sim
  .venv-franka-sim/bin/python -m pip install --quiet --upgrade pip
  .venv-franka-sim/bin/python -m pip install --quiet 'franka-sim==1.1.7'
fi
echo "environment ready: $("$PY" --version) in .venv (franka-sim in .venv-franka-sim)"
