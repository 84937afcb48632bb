#!/usr/bin/env bash
# All set-up, idempotent: venv with the pinned packages, the CMake path fix the ROS wheels need,
# and a colcon build of ros2_ws.  Each step is skipped when its inputs have not changed.
# usage: scripts/setup.sh            (called by every Makefile target)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
log() { printf '[setup] %s\n' "$*"; }

python_bin="${LP_PYTHON:-}"
if [ -z "$python_bin" ]; then
  for c in python3.11 python3 python; do
    if command -v "$c" >/dev/null 2>&1; then python_bin="$c"; break; fi
  done
fi
[ -n "$python_bin" ] || { echo "[setup] no python3 found; install Python 3.11" >&2; exit 1; }

# 1. venv + pinned packages (re-run when requirements/constraints change).
if [ ! -x "$venv/bin/python" ]; then
  log "creating venv with $("$python_bin" --version 2>&1)"
  "$python_bin" -m venv "$venv"
fi
want="$(cat requirements.txt constraints.txt | sha256sum | cut -d' ' -f1)"
stamp="$venv/.lp-requirements.sha256"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  log "installing pinned packages (first time: ~2 min)"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r requirements.txt -c constraints.txt 2>&1 | grep -v "is ignored: it is neither a file nor a directory" || true
  "$venv/bin/python" -m pip check >/dev/null 2>&1 || "$venv/bin/python" -m pip check || true
  "$venv/bin/python" -c "import rclpy, torch, pybullet, cv2, rosbags, sklearn" \
    || { echo "[setup] package install failed" >&2; exit 1; }
  "$venv/bin/python" scripts/fix_ros_cmake.py
  echo "$want" > "$stamp"
else
  log "venv up to date ($venv)"
fi

# 2. colcon build of the workspace (incremental; ~40 s first time, ~10 s after).
# shellcheck source=scripts/env.sh
source "$root/scripts/env.sh"
mkdir -p "$root/ros2_ws/log"
log "colcon build ros2_ws"
(cd "$root/ros2_ws" && colcon build --event-handlers console_cohesion- \
   --cmake-args -DBUILD_TESTING=OFF -Wno-dev > "$root/ros2_ws/log/.last_build.out" 2>&1) || {
  tail -50 "$root/ros2_ws/log/.last_build.out" >&2; echo "[setup] colcon build failed" >&2; exit 1; }
log "ready: source scripts/env.sh (or make shell) for a shell where nodes run"
