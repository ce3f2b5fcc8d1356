#!/usr/bin/env bash
# The README's test command: install what the tests need, then run every test of the project.
#   1. scripts/setup_env.sh: apt libraries for bpy, .venv with maturin/numpy/pytest/bpy/usd-core,
#      the sthr Python module built and installed, its wheel copied into the add-on;
#   2. Rust: rustfmt check, clippy -D warnings, unit and integration tests (release profile);
#   3. Python: the module's tests (tests/python), the headless Blender tests (tests/blender, in
#      bpy 5.0.1) and the release workflow's checks (tests/release);
#   4. the extension's smoke and packaging tests in Blender 4.2 and 4.5 (their venvs are cached
#      in .venv-blender/ between runs): scripts/test_blender_versions.sh --smoke.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
say() { printf '\n[test_all] %s\n' "$*"; }

say "setting up the environment"
bash scripts/setup_env.sh

say "cargo fmt --check"
cargo fmt --all --check

say "cargo clippy (-D warnings)"
cargo clippy --release -p sthr -p sthr-cli --all-targets -- -D warnings
cargo clippy --release -p sthr-python -- -D warnings

say "cargo test (solver and CLI)"
cargo test --release -p sthr -p sthr-cli

say "fuzz the scene parser briefly (the long run: scripts/long_tests.sh)"
bash scripts/fuzz.sh 20

say "pytest (module, Blender add-on in bpy 5.0.1, release workflow)"
set +e
.venv/bin/python -m pytest -q tests/python tests/blender tests/release
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
  echo "[test_all] pytest collected no tests: that is a failure here" >&2
  exit 1
fi
if [[ $rc -ne 0 ]]; then exit $rc; fi

say "Blender 4.2 and 4.5: install, bake, play back, Clear Bake, validation (all tests: test_blender_versions.sh)"
bash scripts/test_blender_versions.sh --smoke 4.2.23 4.5.17
