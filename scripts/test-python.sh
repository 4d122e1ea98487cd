#!/usr/bin/env bash
# The Python package's pytest suite, in a virtual environment this script makes (target/py-venv:
# pytest and numpy from PyPI), against the extension and the CLI built in the same cargo
# profile: dev by default (what `cargo test` already built), release with `--release`.
set -euo pipefail
cd "$(dirname "$0")/.."
profile=debug
flags=(--lib --bins --tests)
if [[ "${1:-}" == "--release" ]]; then profile=release; flags=(--release --lib --bins); fi
command -v python3 >/dev/null || { echo "python3 is missing: the Python package's tests need Python >= 3.9 with venv" >&2; exit 1; }
# The extension is built with the workspace's targets, as `cargo test --workspace` builds them:
# the same targets unify the same features, so only the extension itself compiles. Building
# tm-python on its own (`maturin develop`, `cargo build -p tm-python`) resolves another feature
# set and compiles Burn again. Wheels for users are still built by maturin (README).
cargo build --locked --workspace "${flags[@]}"
# The CLI the tests call: $TRANSMATCH_BIN when given, else the one this build made.
TRANSMATCH_BIN="${TRANSMATCH_BIN:-$PWD/target/$profile/transmatch}"
[[ -x "$TRANSMATCH_BIN" ]] || { echo "$TRANSMATCH_BIN: not an executable transmatch CLI" >&2; exit 1; }
library="target/$profile/lib_transmatch.so"
[[ -f "$library" ]] || library="target/$profile/lib_transmatch.dylib"
[[ -f "$library" ]] || { echo "target/$profile: the extension (lib_transmatch) was not built" >&2; exit 1; }
# Put where the package's Python sources import it from, as an editable install does.
module=crates/tm-python/python/transmatch/_transmatch.abi3.so
cp "$library" "$module.tmp" && mv "$module.tmp" "$module"
[[ -x target/py-venv/bin/python ]] || python3 -m venv target/py-venv
target/py-venv/bin/pip install --quiet --disable-pip-version-check pytest numpy
TRANSMATCH_BIN="$TRANSMATCH_BIN" PYTHONPATH="$PWD/crates/tm-python/python" target/py-venv/bin/python -m pytest -q crates/tm-python/tests
