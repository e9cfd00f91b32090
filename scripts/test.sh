#!/usr/bin/env bash
# The whole test suite: every crate's unit, property and integration tests, and the
# hardware-in-the-loop tests, in the release profile (the vision tests need optimised code).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release "$@"
