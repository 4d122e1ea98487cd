#!/usr/bin/env bash
# The Python package's pytest suite, in a virtual environment this script makes
# (target/py-venv: maturin, pytest, numpy from PyPI), against a release build of the extension
# and of the CLI.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p transmatch
python3 -m venv target/py-venv
target/py-venv/bin/pip install --quiet --disable-pip-version-check maturin pytest numpy
(cd crates/tm-python && VIRTUAL_ENV="$PWD/../../target/py-venv" PATH="$PWD/../../target/py-venv/bin:$PATH" maturin develop --release --quiet)
TRANSMATCH_BIN="$PWD/target/release/transmatch" target/py-venv/bin/python -m pytest -q crates/tm-python/tests
