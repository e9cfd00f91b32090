#!/usr/bin/env bash
# The whole test suite: every crate's unit, property and integration tests, and the
# hardware-in-the-loop tests, in the release profile (the vision tests need optimised code).
set -euo pipefail
cd "$(dirname "$0")/.."
# Every proptest draws from one seed, printed here, so a failure reproduces with
# `PROPTEST_RNG_SEED=<seed> bash scripts/test.sh` (a new seed each run unless given).
export PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-$(od -An -N4 -tu4 /dev/urandom | tr -d ' ')}"
echo "PROPTEST_RNG_SEED=$PROPTEST_RNG_SEED"
cargo test --workspace --release "$@"
