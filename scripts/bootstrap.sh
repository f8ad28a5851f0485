#!/usr/bin/env bash
# Set up everything laiflow needs, idempotently: system libraries, .venv, laiflow and plugins.
# Takes seconds when nothing changed (a stamp holds the hash of every install input).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
VENV=.venv
STAMP=$VENV/.bootstrap-stamp

say() { printf 'bootstrap: %s\n' "$*" >&2; }

# 1. System libraries: open3d needs libusb-1.0; off-screen VTK needs OSMesa.
need=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0\.so\.0' || need+=(libusb-1.0-0)
ldconfig -p 2>/dev/null | grep -q 'libOSMesa\.so' || need+=(libosmesa6)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    say "installing system libraries: ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
  else
    say "missing system libraries: ${need[*]}"
    say "install them first, e.g.: sudo apt-get install ${need[*]}   (conda users: see environment.yml)"
    exit 1
  fi
fi

# 2. Python 3.11+ and the virtual environment.
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  say "laiflow needs Python 3.11 or newer; found: $("$PY" --version 2>&1 || echo none). Set PYTHON=/path/to/python3.11"
  exit 1
fi
[ -x "$VENV/bin/python" ] || { say "creating $VENV"; "$PY" -m venv "$VENV"; }

# 3. laiflow (editable, with dev extras) and the first-party plugins, when their inputs changed.
plugins=$(ls -d plugins/*/ 2>/dev/null | sort || true)
hash=$(cat pyproject.toml scripts/bootstrap.sh $(for p in $plugins; do echo "$p/pyproject.toml"; done) 2>/dev/null | sha256sum | cut -c1-16)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$hash" ] && "$VENV/bin/python" -c 'import laiflow' 2>/dev/null; then
  exit 0
fi
say "installing laiflow and its plugins into $VENV (first time: a minute or two)"
# setuptools >= 77 as the pyprojects' build requirement (SPDX licence), also in the venv itself:
# tests/test_plugins_install.py rebuilds a plugin offline, without build isolation
"$VENV/bin/python" -m pip install -q --upgrade pip "setuptools>=77" >/dev/null
args=(-e ".[dev]")
for p in $plugins; do args+=(-e "$p"); done
"$VENV/bin/python" -m pip install -q "${args[@]}"
echo "$hash" > "$STAMP"
say "ready"
