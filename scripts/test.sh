#!/usr/bin/env bash
# The tests CI runs: the Rust workspace, then the Python package's pytest suite (same dev build).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked
bash scripts/test-python.sh
