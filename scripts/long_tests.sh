#!/usr/bin/env bash
# The long cases that CI leaves out: the ignored Rust tests (the 2 000-face clustered-vs-
# unclustered agreement, ≈ 90 s, and SHELF's, several minutes and ≈ 2 GB), the random closed scenes with 48 cases from a fresh seed, and a
# 10-minute fuzz run of the scene parser.
#   bash scripts/long_tests.sh [FUZZ_SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --release -p sthr -- --ignored --nocapture
seed=$(od -An -N4 -tu4 /dev/urandom | tr -d ' ')
echo "random closed scenes: PROPTEST_RNG_SEED=$seed"
PROPTEST_RNG_SEED=$seed STHR_RANDOM_CASES=48 cargo test --release -p sthr --test stress random_closed_scenes
bash scripts/fuzz.sh "${1:-600}"
