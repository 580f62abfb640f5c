#!/usr/bin/env bash
# Blender tier: imports our USD and BVH into a real Blender 4.5 LTS (the PyPI package `bpy`) and checks every bone.
# bpy needs Python 3.11 exactly and numpy<2, so it lives in its own venv, cached outside the clone and keyed by
# the bpy series so CI builds it once. Usage: bash .ci/blender.sh [--setup-only] [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."

BPY_SERIES="4.5"
BPY_VENV="${SIMDIFF_BPY_VENV:-$HOME/.cache/simdiff/bpy-$BPY_SERIES}"
SECONDS=0

setup_bpy() {
  if [ -x "$BPY_VENV/bin/python" ] && "$BPY_VENV/bin/python" -c "import bpy" >/dev/null 2>&1; then
    echo "bpy venv: cached at $BPY_VENV"
    return 0
  fi
  local py
  py="$(command -v python3.11 || true)"
  if [ -z "$py" ]; then
    echo "SKIP Blender tier: bpy $BPY_SERIES needs python3.11, which is not on PATH"
    return 1
  fi
  echo "bpy venv: building $BPY_VENV (bpy==$BPY_SERIES.*, ~800 MB, once)"
  rm -rf "$BPY_VENV.partial"
  mkdir -p "$(dirname "$BPY_VENV")"
  if ! "$py" -m venv "$BPY_VENV.partial" \
     || ! "$BPY_VENV.partial/bin/python" -m pip install --quiet --upgrade pip \
     || ! "$BPY_VENV.partial/bin/python" -m pip install --quiet "bpy==$BPY_SERIES.*" "numpy<2" \
     || ! "$BPY_VENV.partial/bin/python" -c "import bpy"; then
    rm -rf "$BPY_VENV.partial"
    echo "SKIP Blender tier: could not install bpy==$BPY_SERIES.* (see pip output above)"
    return 1
  fi
  # Renamed only once complete, so an interrupted install never passes for a cached one.
  rm -rf "$BPY_VENV"
  mv "$BPY_VENV.partial" "$BPY_VENV"
}

if ! setup_bpy; then
  echo "Blender tier skipped after ${SECONDS}s"
  exit 0
fi
echo "bpy venv ready: ${SECONDS}s ($("$BPY_VENV/bin/python" -c 'import bpy; print(bpy.app.version_string)' 2>/dev/null | tail -n 1))"
if [ "${1:-}" = "--setup-only" ]; then exit 0; fi

export SIMDIFF_BPY_PYTHON="$BPY_VENV/bin/python"
SECONDS=0
set +e
.venv/bin/python -m pytest -m blender "$@"
rc=$?
set -e
echo "Blender tests: ${SECONDS}s"
# pytest exits 5 when nothing is selected; anything else non-zero is a failure.
if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then exit "$rc"; fi
