#!/usr/bin/env bash
# The README's main job: build the sthr command line and bake a built-in example, the paper's
# SPOTS scene (a closed room, four boxes, four spotlights sweeping the walls, 600 frames at
# 25 fps), with space-time radiosity (M2). Results go to out/spots/ (one .npy per object with
# radiance per frame and corner, solution.json with the statistics).
# Usage: bash scripts/run_example.sh [SCENE] (cornell, spots, ...; default spots)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
SCENE="${1:-spots}"
if ! command -v cargo >/dev/null 2>&1; then
  echo "cargo is needed (the Rust toolchain)" >&2
  exit 1
fi
echo "[run_example] building the sthr command line (release)"
cargo build --release -q -p sthr-cli
echo "[run_example] solving the built-in scene '$SCENE'"
./target/release/sthr info --scene "$SCENE"
./target/release/sthr solve --scene "$SCENE" --out "out/$SCENE"
