#!/usr/bin/env bash
# Builds the fiberrs wheel, installs it into .venv (not the source tree; scripts/install.sh), and
# runs the quality gates (ruff check, ruff format --check, the Python layers contract
# (lint-imports, [tool.importlinter] in pyproject.toml), mypy on the package, mypy.stubtest of
# the _core.pyi stub against the built extension, cargo fmt/clippy) and the whole default test
# suite: the Rust kernel tests (cargo test, then again on the portable SIMD path, and on an
# AVX-512 machine the kernel integration tests on the AVX2 path too) and pytest. Long physics
# runs are marked `slow` and excluded; run them with `bash scripts/test.sh -m slow`. Extra
# arguments are passed to pytest.
#
# The Rust half (cargo fmt, clippy, cargo test twice) needs no wheel: it runs in the background,
# beside the wheel's build and the Python half, into a log printed once pytest is done (the
# release build's fat-LTO step runs on one core; the other one builds the tests meanwhile).
# Every step still runs and any failure fails the script (docs/development.md, "Building and
# testing").
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
LOGS=$(mktemp -d)
RUST_PID=
# On any exit: stop the Rust half if it still runs (its own process group), remove the logs.
trap '[ -z "$RUST_PID" ] || kill -- -"$RUST_PID" 2>/dev/null || true; rm -rf "$LOGS"' EXIT
trap 'exit 130' INT TERM
# A fresh build (CI) gains nothing from incremental compilation's bookkeeping.
[ -z "${CI:-}" ] || export CARGO_INCREMENTAL=0

rust_half() {
    echo "== cargo fmt --check, cargo clippy, cargo test =="
    cargo fmt --check
    cargo clippy --all-targets --features python -- -D warnings
    cargo test 2>&1 | tee "$LOGS/cargo.log"
    echo "== cargo test --tests with FIBERRS_ISA=portable (the portable kernels end to end) =="
    # The kernel tests above compare every SIMD path this CPU runs with the portable one; this
    # run takes the portable path through every integration test as well (src/simd.rs). Same
    # profile and features: the binaries built above are run again, nothing is rebuilt.
    FIBERRS_ISA=portable cargo test --tests 2>&1 | tee "$LOGS/cargo-portable.log"
    if grep -qw avx512f /proc/cpuinfo 2>/dev/null; then
        # The best path here is AVX-512: the kernel tests' integration half once more on the
        # AVX2 path (a few seconds; the unit tests above already compare every path in one
        # process). The binaries built above, nothing rebuilt.
        echo "== cargo test (kernel integration tests) with FIBERRS_ISA=avx2 =="
        FIBERRS_ISA=avx2 cargo test --test rpy_kernels --test rpy_simd --test simd --test wall \
            --test mobility 2>&1 | tee "$LOGS/cargo-avx2.log"
    fi
}
set -m # the Rust half in a process group of its own, so that the trap above can stop it whole
rust_half >"$LOGS/rust.log" 2>&1 &
RUST_PID=$!
set +m

bash scripts/install.sh dev,movie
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
echo "== pytest (fiberrs imported from $(cd / && "$REPO/.venv/bin/python" -c 'import fiberrs; print(fiberrs.__file__)')) =="
PYTEST_RC=0
.venv/bin/python -m pytest -p no:cacheprovider "$@" 2>&1 | tee "$LOGS/pytest.log" || PYTEST_RC=$?
# The Rust half's output, whole, once it is done; its exit status is checked after pytest's.
RUST_RC=0
wait "$RUST_PID" || RUST_RC=$?
RUST_PID=
cat "$LOGS/rust.log"
[ "$RUST_RC" -eq 0 ] || { echo "the Rust half failed (exit $RUST_RC)"; exit "$RUST_RC"; }
[ "$PYTEST_RC" -eq 0 ] || exit "$PYTEST_RC"
echo "== summary =="
echo "cargo test:"
grep -E "^test result:" "$LOGS/cargo.log"
echo "cargo test (FIBERRS_ISA=portable):"
grep -E "^test result:" "$LOGS/cargo-portable.log"
if [ -f "$LOGS/cargo-avx2.log" ]; then
    echo "cargo test (FIBERRS_ISA=avx2, kernel integration tests):"
    grep -E "^test result:" "$LOGS/cargo-avx2.log"
fi
echo "pytest:"
tail -n 1 "$LOGS/pytest.log"
