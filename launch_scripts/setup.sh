#!/usr/bin/env bash
# flycam one-step setup: venv at .venv with the pinned wheels (requirements.lock),
# the CMake path fix, the build of flycam_msgs into install/, the four Python packages.
# Idempotent; each part is skipped when its stamp matches its inputs (second run < 10 s).
# Usage: launch_scripts/setup.sh            (one line per action, updated in place on a terminal
#                                            while it runs; one line on error)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
INSTALL="$ROOT/install"
BUILD="$ROOT/build"
LOG_DIR="$ROOT/build/setup-logs"
PY="${FLYCAM_PYTHON:-python3}"

# shellcheck source=stage.sh
source "$(dirname "${BASH_SOURCE[0]}")/stage.sh"
die() { echo "flycam setup: $*" >&2; exit 1; }
say() { echo "flycam setup: $*"; }
hash_of() { cat "$@" | sha256sum | cut -c1-16; }

command -v "$PY" >/dev/null 2>&1 || die "no '$PY' on PATH (CPython 3.11 is needed for the ROS 2 Jazzy wheels)"
"$PY" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' \
  || die "'$PY' is $("$PY" -c 'import sys; print(sys.version.split()[0])'); the ROS 2 Jazzy wheels need CPython 3.11"
command -v cmake >/dev/null 2>&1 || die "no 'cmake' on PATH (needed to build flycam_msgs; apt-get install cmake)"
command -v make >/dev/null 2>&1 || die "no 'make' on PATH (needed to build flycam_msgs; apt-get install make)"
command -v g++ >/dev/null 2>&1 || command -v c++ >/dev/null 2>&1 || die "no C++ compiler on PATH (apt-get install g++)"
mkdir -p "$LOG_DIR"

# 1. venv and pinned wheels
if [ ! -x "$VENV/bin/python" ]; then
  run_stage "creating $VENV" "$LOG_DIR/venv.log" "$PY" -m venv "$VENV" \
    || die "python3 -m venv failed (see $LOG_DIR/venv.log; apt-get install python3-venv?)"
fi
lock_hash="$(hash_of "$ROOT/requirements.lock")"
if [ "$(cat "$VENV/.flycam-lock" 2>/dev/null)" != "$lock_hash" ]; then
  if ! run_stage "installing pinned wheels (requirements.lock, ~40 s; log in $LOG_DIR/pip.log)" "$LOG_DIR/pip.log" \
      "$VENV/bin/python" -m pip install --disable-pip-version-check --progress-bar off -r "$ROOT/requirements.lock"; then
    if grep -qiE "Could not find a version|connection|resolve|Network is unreachable|Max retries" "$LOG_DIR/pip.log"; then
      die "cannot download the pinned wheels: package registry unreachable or version missing (see $LOG_DIR/pip.log)"
    fi
    die "pip install -r requirements.lock failed (see $LOG_DIR/pip.log)"
  fi
  echo "$lock_hash" >"$VENV/.flycam-lock"
  rm -f "$VENV/.flycam-cmake-fixed"
fi

# 2. CMake include paths of the generator wheels
if [ ! -f "$VENV/.flycam-cmake-fixed" ]; then
  n="$("$VENV/bin/python" "$ROOT/launch_scripts/fix_cmake_paths.py")" || die "fixing the wheels' CMake paths failed"
  say "rewrote build-machine include paths in $n CMake files"
  touch "$VENV/.flycam-cmake-fixed"
fi

# 3. flycam_msgs (ament_cmake + rosidl) into install/
msgs_hash="$(hash_of "$ROOT"/src/flycam_msgs/CMakeLists.txt "$ROOT"/src/flycam_msgs/package.xml "$ROOT"/src/flycam_msgs/msg/*.msg)"
if [ "$(cat "$INSTALL/.flycam-msgs" 2>/dev/null)" != "$msgs_hash" ]; then
  rm -rf "$BUILD/flycam_msgs" "$INSTALL"
  mkdir -p "$BUILD/flycam_msgs"
  build_msgs() (
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH" VIRTUAL_ENV="$VENV"
    cd "$BUILD/flycam_msgs"
    cmake "$ROOT/src/flycam_msgs" -DCMAKE_INSTALL_PREFIX="$INSTALL" -DCMAKE_BUILD_TYPE=Release \
      -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF
    make -j"$(nproc)" install
  )
  run_stage "building flycam_msgs (~40 s; log in $LOG_DIR/msgs.log)" "$LOG_DIR/msgs.log" build_msgs \
    || die "building flycam_msgs failed (see $LOG_DIR/msgs.log)"
  echo "$msgs_hash" >"$INSTALL/.flycam-msgs"
fi

# 4. the Python packages, editable
py_hash="$(hash_of "$ROOT"/src/flycam_*/setup.py "$ROOT"/src/flycam_*/setup.cfg "$ROOT"/src/flycam_*/package.xml)"
if [ "$(cat "$VENV/.flycam-pkgs" 2>/dev/null)" != "$py_hash" ]; then
  run_stage "installing flycam_agent, flycam_world, flycam_tools, flycam_px4 (editable)" "$LOG_DIR/pkgs.log" \
    "$VENV/bin/python" -m pip install --disable-pip-version-check --no-deps --no-build-isolation \
    -e "$ROOT/src/flycam_agent" -e "$ROOT/src/flycam_world" -e "$ROOT/src/flycam_tools" -e "$ROOT/src/flycam_px4" \
    || die "installing the flycam Python packages failed (see $LOG_DIR/pkgs.log)"
  echo "$py_hash" >"$VENV/.flycam-pkgs"
fi
# ament_python puts the console scripts in lib/<package> (where `ros2 run` looks); link them into the venv's
# bin too, so every flycam-* command is on PATH wherever the venv is (env.sh, `source .venv/bin/activate`)
for script in "$VENV"/lib/flycam_*/flycam-*; do
  if [ -e "$script" ]; then ln -sf "$script" "$VENV/bin/$(basename "$script")"; fi
done
