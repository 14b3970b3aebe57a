#!/usr/bin/env bash
# Builds the fiberrs wheel, installs it into .venv (not the source tree; scripts/install.sh), and
# runs the quality gates (ruff check, ruff format --check, the Python layers contract
# (lint-imports, [tool.importlinter] in pyproject.toml), mypy on the package, mypy.stubtest of
# the _core.pyi stub against the built extension, cargo fmt/clippy) and the whole default test
# suite: the Rust kernel tests (cargo test, then again on the portable SIMD path) and pytest. Long physics runs are marked `slow` and
# excluded; run them with `bash scripts/test.sh -m slow`. Extra arguments are passed to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
bash scripts/install.sh dev,movie
LOGS=$(mktemp -d)
trap 'rm -rf "$LOGS"' EXIT
echo "== ruff check, ruff format --check =="
LINTED=(python tests examples benches scripts)
.venv/bin/ruff check "${LINTED[@]}"
.venv/bin/ruff format --check "${LINTED[@]}"
echo "== lint-imports: the Python layers (docs/development.md, \"Layers\") =="
# From /, so that the installed package is the one whose imports are read.
(cd / && "$REPO/.venv/bin/lint-imports" --config "$REPO/pyproject.toml")
echo "== mypy python/fiberrs ([tool.mypy] in pyproject.toml) =="
.venv/bin/python -m mypy python/fiberrs
echo "== mypy.stubtest: python/fiberrs/_core.pyi against the installed extension =="
# From /, so that the installed wheel (not the source tree) is what is checked.
(cd / && "$REPO/.venv/bin/python" -m mypy.stubtest fiberrs._core)
echo "== cargo fmt --check, cargo clippy, cargo test =="
cargo fmt --check
cargo clippy --all-targets --features python -- -D warnings
cargo test 2>&1 | tee "$LOGS/cargo.log"
echo "== cargo test --tests with FIBERRS_ISA=portable (the portable kernels end to end) =="
# The kernel tests above compare every SIMD path this CPU runs with the portable one; this run
# takes the portable path through every integration test as well (src/simd.rs).
FIBERRS_ISA=portable cargo test --tests 2>&1 | tee "$LOGS/cargo-portable.log"
echo "== pytest (fiberrs imported from $(cd / && "$REPO/.venv/bin/python" -c 'import fiberrs; print(fiberrs.__file__)')) =="
.venv/bin/python -m pytest -p no:cacheprovider "$@" 2>&1 | tee "$LOGS/pytest.log"
echo "== summary =="
echo "cargo test:"
grep -E "^test result:" "$LOGS/cargo.log"
echo "cargo test (FIBERRS_ISA=portable):"
grep -E "^test result:" "$LOGS/cargo-portable.log"
echo "pytest:"
tail -n 1 "$LOGS/pytest.log"
