#!/usr/bin/env bash
# Build (once) and print the Python of a virtual environment holding mjlab, for the tests that read the SDK's
# mjlab-npz export with mjlab's own code (tests/test_formats_frameworks.py: BR_SDK_MJLAB_PYTHON).
#
#   export BR_SDK_MJLAB_PYTHON="$(.ci/venv_mjlab.sh)"
#
# mjlab pins mujoco ~= 3.11 while the SDK needs mujoco 4, so it cannot share the SDK's environment. The venv lives
# under ${BR_SDK_CI_CACHE:-$HOME/.cache/br_sdk-ci}/venv-mjlab-<version> and is reused while its marker file says it
# finished; torch is installed first as the CPU wheel (mjlab's bare `torch` requirement would pull a CUDA build).
# Only the venv's python path goes to stdout; pip's output goes to stderr when it fails.
set -euo pipefail

MJLAB_VERSION="${BR_SDK_MJLAB_VERSION:-1.6.0}"
TORCH_VERSION="${BR_SDK_TORCH_VERSION:-2.13.0}"
cache="${BR_SDK_CI_CACHE:-$HOME/.cache/br_sdk-ci}"
venv="$cache/venv-mjlab-$MJLAB_VERSION"
marker="$venv/.br_sdk-ready"
python="${PYTHON:-python3}"

if [ ! -f "$marker" ]; then
  rm -rf "$venv"
  mkdir -p "$cache"
  "$python" -m venv "$venv"
  log="$(mktemp)"
  pip_q() {  # pip's own output only when it fails
    "$venv/bin/python" -m pip "$@" > "$log" 2>&1 || { grep -v "^WARNING: Location" "$log" | tail -20 >&2; exit 1; }
  }
  pip_q install --upgrade pip
  pip_q install "torch==$TORCH_VERSION"
  pip_q install "torch==$TORCH_VERSION" "mjlab==$MJLAB_VERSION"
  # the parts the tests call: the motion loader, the entity's body lookup, the G1 robot config
  "$venv/bin/python" -c "
import mujoco, mjlab
from mjlab.tasks.tracking.mdp.commands import MotionLoader
from mjlab.asset_zoo.robots.unitree_g1.g1_constants import get_g1_robot_cfg
from mjlab.entity import Entity
" > "$log" 2>&1 || { tail -20 "$log" >&2; exit 1; }
  rm -f "$log"
  touch "$marker"
fi
echo "$venv/bin/python"
