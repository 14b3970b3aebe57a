#!/usr/bin/env bash
# Builds the fiberrs wheel (maturin, release mode) and installs it into .venv (created if
# missing) with the extras given as the first argument (default "dev,movie"), so that what the
# tests and the documentation import is the installed wheel, not the source tree. Used by
# scripts/test.sh and scripts/docs.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS=${1:-dev,movie}
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "maturin>=1.9,<2"
rm -rf dist
.venv/bin/maturin build --release --quiet --out dist
.venv/bin/python -m pip install --quiet --force-reinstall --no-deps dist/fiberrs-*.whl
.venv/bin/python -m pip install --quiet "$(ls dist/fiberrs-*.whl)[$EXTRAS]"
