#!/usr/bin/env bash
# Fuzz the scene-file parser for a bounded time (default 600 s): the proptest fuzz targets in
# rust/sthr/tests/stress.rs (`fuzz_parser_*`) in rounds of STHR_FUZZ_CASES cases, each round with
# fresh random seeds, until the time is used up. A failure stops at once with proptest's
# minimal failing input (and its seed in rust/sthr/tests/stress.proptest-regressions).
#   bash scripts/fuzz.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
budget="${1:-600}"
cases="${STHR_FUZZ_CASES:-20000}"
cargo test --release -p sthr --test stress --no-run -q
end=$(( $(date +%s) + budget ))
rounds=0
while [ "$(date +%s)" -lt "$end" ]; do
  STHR_FUZZ_CASES="$cases" cargo test --release -q -p sthr --test stress fuzz_parser >/dev/null
  rounds=$((rounds + 1))
done
echo "fuzz: $rounds rounds × $cases cases × 2 targets without a failure in ${budget}s"
