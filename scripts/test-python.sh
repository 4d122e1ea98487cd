#!/usr/bin/env bash
# The Python package's pytest suite, in a virtual environment this script makes (target/py-venv:
# maturin, pytest, numpy from PyPI), against the extension built by `maturin develop` and the
# CLI, both in the same cargo profile: dev by default (what `cargo test` already built), release
# with `--release`.
set -euo pipefail
cd "$(dirname "$0")/.."
profile=debug
flags=()
if [[ "${1:-}" == "--release" ]]; then profile=release; flags=(--release); fi
command -v python3 >/dev/null || { echo "python3 is missing: the Python package's tests need Python >= 3.9 with venv" >&2; exit 1; }
# The CLI the tests call: $TRANSMATCH_BIN when given (scripts/test.sh passes the one `cargo test
# --workspace` built: building it alone would unify features differently and rebuild Burn).
if [[ -z "${TRANSMATCH_BIN:-}" ]]; then
  cargo build --locked -p transmatch "${flags[@]}"
  TRANSMATCH_BIN="$PWD/target/$profile/transmatch"
fi
[[ -x "$TRANSMATCH_BIN" ]] || { echo "$TRANSMATCH_BIN: not an executable transmatch CLI" >&2; exit 1; }
[[ -x target/py-venv/bin/python ]] || python3 -m venv target/py-venv
target/py-venv/bin/pip install --quiet --disable-pip-version-check maturin pytest numpy
venv="$PWD/target/py-venv"
(cd crates/tm-python && VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" maturin develop --quiet "${flags[@]}")
TRANSMATCH_BIN="$TRANSMATCH_BIN" target/py-venv/bin/python -m pytest -q crates/tm-python/tests
