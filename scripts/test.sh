#!/usr/bin/env bash
# The tests CI runs: the Rust workspace. The Python package's suite is scripts/test-python.sh
# (release build; not yet in CI: a debug build of the extension aborts when the model loads).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked
