#!/usr/bin/env bash
# The whole test suite, as CI runs it: Rust formatting, clippy and tests; the Python package
# built from its sdist into a wheel and installed; ruff; pytest against the installed package.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

step() { printf '\n==> %s\n' "$*"; }

# Property tests draw from fixed seeds here, so that a run is reproducible; run them by hand
# without these for fresh draws.
export PROPTEST_RNG_SEED=${PROPTEST_RNG_SEED:-20261213}
export HYPOTHESIS_PROFILE=${HYPOTHESIS_PROFILE:-ci}

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "cargo test"
cargo test --workspace --locked

step "build the sdist, then the wheel from it, and install that wheel with the test tools"
rm -rf target/dist
pip_q() { "$PY" -m pip install -q --disable-pip-version-check "$@"; }
pip_q build
"$PY" -m build --outdir target/dist .
wheel=$(ls target/dist/manigraph-*.whl)
case "$wheel" in
*-abi3-*) ;; # one wheel for every CPython >= 3.10
*) echo "expected an abi3 wheel, got $wheel" >&2; exit 1 ;;
esac
# The wheel itself, never a cached build of an older sdist at the same path, into a clean
# package folder: an extension left by an older install with another ABI tag would shadow it.
"$PY" -m pip uninstall -q -y manigraph 2>/dev/null || true
site=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
rm -rf "$site/manigraph"
pip_q --force-reinstall --no-deps --no-cache-dir "$wheel"
pip_q "$wheel[test]"

step "ruff"
"$PY" -m ruff check .
"$PY" -m ruff format --check .

step "pytest (the installed package, not the checkout)"
cd tests
"$PY" -m pytest -q -p no:cacheprovider
