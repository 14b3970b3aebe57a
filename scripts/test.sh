#!/usr/bin/env bash
# Builds the fiberrs wheel, installs it into .venv (not the source tree), and runs the whole
# default test suite: the Rust kernel tests (cargo test) and pytest. Long physics runs are
# marked `slow` and excluded; run them with `bash scripts/test.sh -m slow`.
# Extra arguments are passed to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "maturin>=1.9,<2"
rm -rf dist
.venv/bin/maturin build --release --quiet --out dist
.venv/bin/python -m pip install --quiet --force-reinstall --no-deps dist/fiberrs-*.whl
.venv/bin/python -m pip install --quiet "$(ls dist/fiberrs-*.whl)[dev,movie]"
echo "== cargo fmt --check, cargo clippy, cargo test =="
cargo fmt --check
cargo clippy --all-targets --features python -- -D warnings
cargo test
echo "== pytest (fiberrs imported from $(cd / && "$REPO/.venv/bin/python" -c 'import fiberrs; print(fiberrs.__file__)')) =="
.venv/bin/python -m pytest -p no:cacheprovider "$@"
