#!/usr/bin/env bash
# The tests CI runs: the Rust workspace, then the Python package's pytest suite (same dev build).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
# Libraries, binaries and integration tests, then the doc tests: naming the targets leaves the
# examples unbuilt (study tools; clippy --all-targets in .ci/run still checks that they compile).
cargo test --workspace --locked --lib --bins --tests
cargo test --workspace --locked --doc
echo "tests: the Rust workspace took $((SECONDS - start)) s" >&2
start=$SECONDS
# On the dev build `cargo test` made: only the extension compiles, the CLI is the tests' one.
bash scripts/test-python.sh
echo "tests: the Python package took $((SECONDS - start)) s" >&2
