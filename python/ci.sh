#!/usr/bin/env bash
# CI of the Python bindings, called by .ci/run after the cargo tests: formatting and lints of
# the extension crate, then `pip install ./python` into a fresh virtual environment (the whole
# set-up a user does) and the pytest suite, which compares the bindings with the `qilc` binary
# of the root crate (QILC_BIN, built below) and qilc.mujoco with MuJoCo (installed below).
set -euo pipefail
cd "$(dirname "$0")/.."

python=${PYTHON:-python3}
ci_start=$(date +%s)

echo "== python: cargo fmt --check -p qilc-python"
cargo fmt -p qilc-python --check

echo "== python: cargo clippy -p qilc-python --all-targets -- -D warnings"
cargo clippy -p qilc-python --all-targets -- -D warnings

echo "== python: the bindings need the maths alone (no clap, plotters, indicatif)"
if cargo tree -p qilc-python -e normal --prefix none | grep -E '^(clap|plotters|indicatif) v'; then
  echo "qilc-python depends on a command-line crate: qilc must be used with default-features = false" >&2
  exit 1
fi

# The CLI comparisons call the root crate's binary directly (QILC_BIN) rather than through
# `cargo run` per call. .ci/run passes the one `cargo test --release` built (with the
# dev-dependencies' features: `cargo build` would compile the dependencies again); run alone,
# this script builds it.
if [ -z "${QILC_BIN:-}" ] || [ ! -x "$QILC_BIN" ]; then
  start=$(date +%s)
  cargo build --release --quiet --bin qilc
  export QILC_BIN="${CARGO_TARGET_DIR:-$PWD/target}/release/qilc"
  echo "cargo build --release --bin qilc: $(( $(date +%s) - start )) s"
fi
echo "python: the CLI comparisons use $QILC_BIN"

# A fresh venv every time, but always at the same path: maturin hands the interpreter's path to
# PyO3's build script (PYO3_PYTHON), so a new random path would rebuild pyo3, numpy and the
# extension crate on every run (minutes on 2 cores) for nothing.
venv="${CARGO_TARGET_DIR:-$PWD/target}/python-ci-venv"
rm -rf "$venv"
trap 'rm -rf "$venv"' EXIT
echo "== python: pip install ./python into a fresh venv ($("$python" --version))"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
start=$(date +%s)
"$venv/bin/python" -m pip install --quiet ./python
echo "pip install ./python: $(( $(date +%s) - start )) s"
"$venv/bin/python" -m pip install --quiet pytest numpy
# MuJoCo, the independent plant of tests/test_mujoco.py (qilc.mujoco), from the package index.
# Measured: 71 s with an empty pip cache (mujoco, mujoco-core and six small wheels), 10-18 s
# from pip's cache.
start=$(date +%s)
"$venv/bin/python" -m pip install --quiet mujoco
echo "pip install mujoco: $(( $(date +%s) - start )) s ($("$venv/bin/python" -c 'import mujoco; print("mujoco", mujoco.__version__)'))"

echo "== python: pytest"
cd python
start=$(date +%s)
"$venv/bin/python" -m pytest -q --durations=5 tests
echo "pytest: $(( $(date +%s) - start )) s; python/ci.sh: $(( $(date +%s) - ci_start )) s"
