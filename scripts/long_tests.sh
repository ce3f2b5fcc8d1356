#!/usr/bin/env bash
# The long cases that CI leaves out: the ignored Rust tests (the 2 000-face clustered-vs-
# unclustered agreement, ≈ 90 s) and a 10-minute fuzz run of the scene parser.
#   bash scripts/long_tests.sh [FUZZ_SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --release -p sthr -- --ignored --nocapture
bash scripts/fuzz.sh "${1:-600}"
