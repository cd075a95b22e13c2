#!/usr/bin/env bash
# Idempotent set-up: .venv with the pinned dependencies, then the colcon workspace built
# INTO that venv, so `.venv/bin/python` imports our packages and generated interfaces with
# no sourcing and no environment variables. Each step is skipped while its stamp matches,
# so a call with nothing changed takes well under a second.
#
# No --symlink-install: for ament_python it runs `setup.py develop --editable`, which
# writes no .pth and relies on a PYTHONPATH hook in setup.bash, so the package would not
# import from a plain `.venv/bin/python`. We copy-install and rebuild whenever src/ changes.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
cd "$ROOT"
say() { printf 'setup: %s\n' "$*"; }

# ./run and ./test may be started side by side; the second waits instead of racing pip/colcon.
mkdir -p build
exec 9>build/.setup.lock
flock 9

# An inherited guard from another venv's Python would stop the ROS bootstrapper .pth from
# re-executing our Python with our venv's lib/ on LD_LIBRARY_PATH.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE

# Where ROS comes from. An apt install of Jazzy (Ubuntu 24.04) has rclpy, the messages and most
# Python packages (the package.xml rosdep keys): the venv sees them (--system-site-packages) and
# pip adds only what Ubuntu lacks. Otherwise ROS comes from the wheels of requirements.txt.
ROS_APT=/opt/ros/jazzy
if [ -d "$ROS_APT" ]; then
  set +u; source "$ROS_APT/setup.bash"; set -u   # setup.bash reads unset variables
  req_files=(requirements-apt-jazzy.txt)
  pip_args=(-r requirements-apt-jazzy.txt)
  if [ ! -x "$PY" ]; then
    say "creating .venv on ROS 2 Jazzy from apt ($ROS_APT)"
    python3 -m venv --system-site-packages "$VENV"
    # ROS from apt needs its environment: activating the venv sources it, then puts this venv
    # (where the workspace is built) first for ament look-ups and its lib/ (the generated
    # interfaces' libraries carry no RPATH) on the loader path.
    cat >> "$VENV/bin/activate" <<EOS
source "$ROS_APT/setup.bash"
export AMENT_PREFIX_PATH="$VENV:\$AMENT_PREFIX_PATH" LD_LIBRARY_PATH="$VENV/lib:\$LD_LIBRARY_PATH"
EOS
  fi
else
  req_files=(requirements.txt constraints.txt)
  pip_args=(-r requirements.txt -c constraints.txt)
  if [ ! -x "$PY" ]; then
    say "creating .venv (python3.11)"
    python3.11 -m venv "$VENV"
  fi
fi

req_hash="$(cat "${req_files[@]}" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$VENV/.requirements.sha256" 2>/dev/null || true)" != "$req_hash" ]; then
  say "installing requirements (first time: a few minutes, about 6 GB, torch ships CUDA)"
  "$PY" -m pip install -q "${pip_args[@]}"
  rm -f "$VENV/.build.sha256"   # new dependencies: rebuild the workspace against them
  echo "$req_hash" > "$VENV/.requirements.sha256"
else
  say "requirements up to date"
fi

# The message wheels' exported CMake targets name the wheel build machine's include dirs;
# CMake rejects non-existent paths, so any later rosidl/ament_cmake package would fail.
# Checked on every call (cheap grep) because any reinstall of a ROS wheel undoes the fix.
WHEEL_PY_INC=/opt/python/cp311-cp311/include/python3.11
WHEEL_NP_INC=/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy
if grep -lqF -e "$WHEEL_PY_INC" -e "$WHEEL_NP_INC" "$VENV"/share/*/cmake/*.cmake 2>/dev/null; then
  say "pointing the wheels' CMake exports at this interpreter's include dirs"
  "$PY" -c '
import glob, os, re, sys, sysconfig, numpy
py_inc, np_inc = sysconfig.get_paths()["include"], numpy.get_include()
for f in glob.glob(os.path.join(sys.argv[1], "share/*/cmake/*.cmake")):
    s = open(f).read()
    t = re.sub(r"/opt/python/cp311-cp311/lib/python3\.11/site-packages/numpy/(_core/)?include", np_inc, s)
    t = t.replace(sys.argv[2], py_inc)
    if t != s:
        open(f, "w").write(t)
' "$VENV" "$WHEEL_PY_INC"
fi

# ament_index_python (get_package_share_directory, ...) raises without AMENT_PREFIX_PATH;
# default it to the venv in every venv Python, so nodes need no sourcing either.
AMENT_PTH="$(echo "$VENV"/lib/python3.*/site-packages)/tentamorph_ament_prefix.pth"  # 3.11 wheels, 3.12 apt
[ -f "$AMENT_PTH" ] || \
  echo "import os, sys; os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)" > "$AMENT_PTH"

# Content hash of the sources (tracked + untracked, not ignored) and of this script: any
# new, edited or deleted file triggers a rebuild. The files the packages install (designs,
# policies, driver, emulation and vision configs) live in their packages under src/; the
# repo's config/<dir> entries are symlinks into them, so hashing src/ covers them once
# (a pathspec through such a link would list nothing, or the moved files twice).
src_files() {
  if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    git ls-files -z -co --exclude-standard -- src
  else
    find src -type f -print0
  fi
}
build_hash="$( { src_files | grep -zv __pycache__ | while IFS= read -r -d '' f; do
                   [ -f "$f" ] && printf '%s\0' "$f"; done | xargs -0r sha256sum
                 sha256sum tools/setup.sh; } | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$VENV/.build.sha256" 2>/dev/null || true)" != "$build_hash" ]; then
  say "colcon build into .venv"
  # Activate by hand: cmake's FindPython3 and find_package must see the venv first, and
  # without AMENT_PREFIX_PATH the wheel packages drop out of ament index look-ups.
  export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
  # (an apt Jazzy, when sourced, stays on both paths after the venv)
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  # colcon reinstalls over the old copy, so a deleted or renamed module would linger in
  # site-packages and still import: after the build, remove what the last build installed
  # and this one did not. (Deleting everything first would leave a window in which the
  # packages are missing for any process running meanwhile.)
  # setuptools' build/lib copies of an ament_python package keep modules deleted from src/,
  # and colcon would install them again: start each package's copy afresh (cheap).
  rm -rf build/*/build/lib
  old_files="$(mktemp)"
  cat build/*/install.log 2>/dev/null | sort -u > "$old_files" || true
  # src/tf2_msgs stands in for upstream tf2_msgs (no wheel): skip it when a real one is
  # installed. Ours is built into this venv too, so "import tf2_msgs" cannot tell them
  # apart; TF2Error exists only in upstream's.
  skip=()
  "$PY" -c 'from tf2_msgs.msg import TF2Error' 2>/dev/null && skip=(--packages-skip tf2_msgs)
  "$VENV/bin/colcon" build --base-paths src --merge-install --install-base "$VENV" "${skip[@]}"
  cat build/*/install.log 2>/dev/null | sort -u | comm -23 "$old_files" - | xargs -r -d '\n' rm -f
  rm -f "$old_files"
  echo "$build_hash" > "$VENV/.build.sha256"
else
  say "workspace build up to date"
fi

# ament_python puts console scripts in lib/<pkg>/ (where `ros2 run` looks); link them into
# .venv/bin so they are on the venv PATH too. Never replace a real file there; drop links
# whose executable has gone.
find "$VENV/bin" -maxdepth 1 -xtype l -lname '../lib/*' -delete
for pkg_dir in src/*/; do
  pkg="$(basename "$pkg_dir")"
  for exe in "$VENV/lib/$pkg"/*; do
    [ -f "$exe" ] && [ -x "$exe" ] || continue
    link="$VENV/bin/$(basename "$exe")"
    if [ -L "$link" ] || [ ! -e "$link" ]; then ln -sfn "../lib/$pkg/$(basename "$exe")" "$link"; fi
  done
done
# ros2cli is not published as wheels: install the minimal `ros2 run` of tools/ros2, but
# only when no real ros2 (a full ROS 2 install) is on PATH outside this venv.
real_ros2="$(PATH="$(printf '%s' "$PATH" | tr ':' '\n' | grep -vxF "$VENV/bin" | paste -sd: -)" \
             command -v ros2 || true)"
if [ -z "$real_ros2" ]; then
  printf '#!%s\n' "$PY" > "$VENV/bin/ros2.tmp"
  tail -n +2 tools/ros2 >> "$VENV/bin/ros2.tmp"
  chmod +x "$VENV/bin/ros2.tmp" && mv "$VENV/bin/ros2.tmp" "$VENV/bin/ros2"
elif [ -e "$VENV/bin/ros2" ]; then
  rm -f "$VENV/bin/ros2"   # a real ros2 exists: do not shadow it
fi
say "ready"
