#!/usr/bin/env bash
# The tests CI runs: the Rust workspace, then the Python package's pytest suite (same dev build).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked
# `cargo test` built the CLI for the integration tests; the Python tests call that one.
TRANSMATCH_BIN="$PWD/target/debug/transmatch" bash scripts/test-python.sh
