#!/usr/bin/env bash
# Set up shepf_ros in a virtual environment inside the repository (.venv).
#
#   bash scripts/setup.sh          # runtime: the package + its dependencies
#   bash scripts/setup.sh --test   # also the test tools and oracles (pytest, pytest-xdist, filterpy, pymap3d, ruff, mypy)
#
# rclpy and the ROS message packages: when a ROS 2 install is sourced (rclpy importable by the
# system python), the venv sees it (--system-site-packages) and no second rclpy is installed;
# otherwise the PyPI wheels ros-jazzy-rclpy / ros-jazzy-common-interfaces are installed
# (the package's "ros" extra; they exist for Python 3.11).
# The packages are installed by uv when it installs (SHEPF_INSTALLER=pip: by pip), with pip's
# configuration (indexes, links, constraints, certificate), and by pip otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."

extras=""
[ "${1:-}" = "--test" ] && extras="test"

py=""
for cand in python3.11 python3; do
  if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info < (3, 10))'; then
    py="$cand"; break
  fi
done
if [ -z "$py" ]; then
  echo "setup: need Python >= 3.10 (python3.11 preferred); none found" >&2
  exit 1
fi

if ! "$py" -m venv --help >/dev/null 2>&1 || ! "$py" -c 'import ensurepip' >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing python3-venv with apt-get" >&2
    apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
  else
    echo "setup: $py has no working venv module; install python3-venv (Debian/Ubuntu)" >&2
    exit 1
  fi
fi

venv_args=()
if "$py" -c 'import rclpy' >/dev/null 2>&1; then
  echo "setup: using the sourced ROS 2 install's rclpy" >&2
  venv_args+=(--system-site-packages)
else
  extras="${extras:+$extras,}ros"
fi

if [ ! -x .venv/bin/python ]; then
  "$py" -m venv "${venv_args[@]}" .venv
fi
spec="."
[ -n "$extras" ] && spec=".[$extras]"

# uv (from the package index, into the venv) installs the same packages as pip, with pip's
# configuration translated (scripts/uv_args.py), in about half the time; pip when uv or the
# translation is not there, or SHEPF_INSTALLER=pip. Without the packages' bytecode: warm.py
# below writes it for what shepf_ros and its tests import (uv's --compile-bytecode, all of
# site-packages, takes 17 s here).
install_with_uv() {
  [ "${SHEPF_INSTALLER:-uv}" = "uv" ] || return 1
  .venv/bin/python -m pip install -q --disable-pip-version-check uv >/dev/null 2>&1 || return 1
  local lines kind rest
  lines=$(.venv/bin/python scripts/uv_args.py) || return 1
  local args=() env=()
  while read -r kind rest; do
    if [ "$kind" = env ]; then env+=("$rest"); else args+=("$rest"); fi
  done <<<"$lines"
  echo "setup: uv pip install -e '$spec' into .venv" >&2
  if ! env "${env[@]}" .venv/bin/uv pip install --python .venv/bin/python "${args[@]}" -e "$spec" \
      >.venv/uv.log 2>&1; then
    tail -5 .venv/uv.log >&2
    echo "setup: uv pip install failed (full log: .venv/uv.log); trying pip" >&2
    return 1
  fi
}

if ! install_with_uv; then
  .venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip >/dev/null
  echo "setup: pip install -e '$spec' into .venv" >&2
  if ! .venv/bin/python -m pip install --disable-pip-version-check -e "$spec" >.venv/pip.log 2>&1; then
    grep -v -e "is ignored: it is neither" .venv/pip.log | tail -20 >&2
    echo "setup: pip install failed (full log: .venv/pip.log)" >&2
    exit 1
  fi
fi

# The caches every process would otherwise fill again (scripts/warm.py), side by side: the
# compiled kernels, and the bytecode of the installed modules that the package (and its tests) import.
echo "setup: compiling the kernels and the imported modules' bytecode (~20 s the first time)" >&2
.venv/bin/python scripts/warm.py kernels &
kernels_pid=$!
warm_args=(modules)
[ "${1:-}" = "--test" ] && warm_args+=(--test)
.venv/bin/python scripts/warm.py "${warm_args[@]}" >/dev/null || echo "setup: warm.py modules failed (harmless: imports compile their bytecode each time)" >&2
if ! wait "$kernels_pid"; then
  echo "setup: the kernels did not compile (scripts/warm.py kernels)" >&2
  exit 1
fi
echo "setup: done (.venv)" >&2
