#!/usr/bin/env bash
# Builds the fiberrs wheel (maturin, release mode) and installs it into .venv (created if
# missing) with the extras given as the first argument (default "dev,movie"), so that what the
# tests and the documentation import is the installed wheel, not the source tree. Used by
# scripts/test.sh and scripts/docs.sh. The wheel's dependencies (with the extras') are installed
# while it builds: they are read from pyproject.toml and need no wheel.
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS=${1:-dev,movie}
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "maturin>=1.9,<2"
DEPS=$(mktemp)
DEPS_PID=
trap '[ -z "$DEPS_PID" ] || kill "$DEPS_PID" 2>/dev/null || true; rm -f "$DEPS"' EXIT
# The requirements of [project] dependencies and of each extra; none on Python 3.10 (no tomllib):
# then the last install below installs them.
.venv/bin/python - "$EXTRAS" >"$DEPS" <<'PY'
import sys

try:
    import tomllib
except ImportError:
    sys.exit()
with open("pyproject.toml", "rb") as f:
    project = tomllib.load(f)["project"]
reqs = list(project["dependencies"])
for extra in filter(None, sys.argv[1].split(",")):
    reqs += project.get("optional-dependencies", {})[extra]
print("\n".join(reqs))
PY
if [ -s "$DEPS" ]; then
    .venv/bin/python -m pip install --quiet -r "$DEPS" &
    DEPS_PID=$!
fi
rm -rf dist
.venv/bin/maturin build --release --quiet --out dist
if [ -n "$DEPS_PID" ]; then
    wait "$DEPS_PID"
    DEPS_PID=
fi
.venv/bin/python -m pip install --quiet --force-reinstall --no-deps dist/fiberrs-*.whl
.venv/bin/python -m pip install --quiet "$(ls dist/fiberrs-*.whl)[$EXTRAS]"
