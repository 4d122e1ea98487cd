#!/usr/bin/env bash
# Every test of the project: the Rust workspace, then the Python package's pytest suite in a
# virtual environment this script makes (target/py-venv: maturin, pytest, numpy from PyPI).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked
python3 -m venv target/py-venv
target/py-venv/bin/pip install --quiet --disable-pip-version-check maturin pytest numpy
(cd crates/tm-python && VIRTUAL_ENV="$PWD/../../target/py-venv" PATH="$PWD/../../target/py-venv/bin:$PATH" maturin develop --quiet)
TRANSMATCH_BIN="$PWD/target/debug/transmatch" target/py-venv/bin/python -m pytest -q crates/tm-python/tests
