#!/usr/bin/env bash
# Run the headless Blender tests in every Blender version the extension claims (its manifest:
# blender_version_min = 4.2.0): the two LTS lines and the current release, from PyPI's bpy.
#
#   bash scripts/test_blender_versions.sh [--smoke] [--refresh] [VERSION ...]
#
#   VERSION    bpy versions (default: 4.2.23 4.5.17 5.0.1, the newest of 4.2 LTS, 4.5 LTS, 5.0)
#   --smoke    run only the smoke and packaging tests (tests/blender/test_blender_smoke.py,
#              test_blender_packaging.py: install, register, bake, play back, Clear Bake,
#              Blender's extension validation) instead of all of tests/blender; CI runs this on
#              4.2 and 4.5 (scripts/test_all.sh), besides the whole suite on 5.0
#   --refresh  reinstall each venv's packages even if its stamp says they are there
#
# For each version, a venv .venv-blender/<version>/ (STHR_BLENDER_VENVS to move it) gets bpy of
# that version, the numpy its bpy needs, pytest and usd-core; a stamp file records what was
# installed, so a second run installs nothing. The sthr module is NOT installed into these
# venvs: the extension zip is built once (scripts/build_addon.py with the newest version's
# Blender builder, from the wheel in addon/space_time_radiosity/wheels/ that setup_env.sh
# builds) and each run installs that zip the way a user does (Blender's Install from Disk, which
# installs the bundled wheel), then runs the tests against the installed copy
# (STHR_TEST_EXTENSION, see tests/blender/conftest.py). Logs: .venv-blender/logs/<version>.log.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
say() { printf '[versions] %s\n' "$*"; }

DEFAULT_VERSIONS=(4.2.23 4.5.17 5.0.1)
MODE=full
REFRESH=0
VERSIONS=()
for arg in "$@"; do
  case "$arg" in
    --smoke) MODE=smoke ;;
    --refresh) REFRESH=1 ;;
    -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
    -*) echo "unknown option $arg" >&2; exit 2 ;;
    *) VERSIONS+=("$arg") ;;
  esac
done
((${#VERSIONS[@]})) || VERSIONS=("${DEFAULT_VERSIONS[@]}")

# numpy per Blender line: bpy 4.5.x pins numpy>=1.26,<2 and 5.0.1 pins 1.26.4; bpy 4.2.x does
# not pin numpy at all (pip would pick numpy 2), so it gets the same 1.26.4 as the others.
numpy_for() {
  case "$1" in
    4.2.*|4.5.*|5.0.*) echo "1.26.4" ;;
    *) echo "" ;;  # unknown line: whatever its bpy asks for
  esac
}
PYTEST="pytest==9.2.0"
USD="usd-core==26.11"

if [[ "$MODE" == smoke ]]; then
  TESTS=(tests/blender/test_blender_smoke.py tests/blender/test_blender_packaging.py)
else
  TESTS=(tests/blender)
fi

PYTHON="${PYTHON:-python3}"
if ! "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' 2>/dev/null; then
  if command -v python3.11 >/dev/null 2>&1; then PYTHON=python3.11; else
    echo "bpy needs Python 3.11 exactly; set PYTHON=/path/to/python3.11" >&2; exit 1
  fi
fi
VENVS="${STHR_BLENDER_VENVS:-$ROOT/.venv-blender}"
mkdir -p "$VENVS/logs"
export PIP_DISABLE_PIP_VERSION_CHECK=1

shopt -s nullglob
wheels=("$ROOT"/addon/space_time_radiosity/wheels/sthr-*.whl)
shopt -u nullglob
if ((${#wheels[@]} == 0)); then
  echo "no sthr wheel in addon/space_time_radiosity/wheels/: run bash scripts/setup_env.sh first" >&2
  exit 1
fi

# --- 1. one venv per version (cached) --------------------------------------------------------
for v in "${VERSIONS[@]}"; do
  venv="$VENVS/$v"
  reqs=("bpy==$v" "$PYTEST" "$USD")
  np="$(numpy_for "$v")"
  [[ -n "$np" ]] && reqs+=("numpy==$np")
  want="$(printf '%s\n' "${reqs[@]}" | sort)"
  stamp="$venv/.sthr-requirements"
  if [[ $REFRESH == 0 && -x "$venv/bin/python" && -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
    say "bpy $v: venv cached ($venv)"
    continue
  fi
  t0=$SECONDS
  [[ -x "$venv/bin/python" ]] || "$PYTHON" -m venv "$venv"
  say "bpy $v: installing ${reqs[*]}"
  "$venv/bin/python" -m pip install --quiet "${reqs[@]}"
  # The sthr module must come from the extension's wheel, never from the venv.
  if "$venv/bin/python" -c 'import importlib.util as u, sys; sys.exit(0 if u.find_spec("sthr") else 1)'; then
    "$venv/bin/python" -m pip uninstall --quiet --yes sthr
  fi
  printf '%s\n' "$want" > "$stamp"
  say "bpy $v: venv ready in $((SECONDS - t0)) s"
done

# --- 2. the extension zip, built once --------------------------------------------------------
newest="$(printf '%s\n' "${VERSIONS[@]}" | sort -V | tail -n1)"
DIST="$VENVS/dist"
rm -rf "$DIST"
"$VENVS/$newest/bin/python" scripts/build_addon.py --out "$DIST" --no-legacy >"$VENVS/logs/build.log" 2>&1 || {
  cat "$VENVS/logs/build.log" >&2; exit 1; }
ZIP="$(ls "$DIST"/space_time_radiosity-*.zip | head -n1)"
say "extension: ${ZIP#"$ROOT"/} (built and validated with bpy $newest's extension tool)"

# --- 3. the tests, per version ---------------------------------------------------------------
declare -a summary
failed=0
for v in "${VERSIONS[@]}"; do
  log="$VENVS/logs/$v.log"
  say "bpy $v: pytest ${TESTS[*]} (log: ${log#"$ROOT"/})"
  t0=$(date +%s.%N)
  set +e
  STHR_TEST_EXTENSION="$ZIP" "$VENVS/$v/bin/python" -m pytest -q -p no:cacheprovider "${TESTS[@]}" >"$log" 2>&1
  rc=$?
  set -e
  secs=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
  result="$( (grep -E '^=*\s*[0-9]+ (passed|failed|skipped|error)|no tests ran' "$log" || true) | tail -n1 | sed -E 's/^=+ //; s/ =+$//')"
  if [[ $rc -ne 0 ]]; then
    failed=1
    grep -E '^(FAILED|ERROR) ' "$log" | sed 's/^/    /' || true
    [[ -n "$result" ]] || tail -n 20 "$log"
  fi
  summary+=("bpy $v ($MODE): ${result:-exit $rc}, ${secs} s wall")
done

say "summary"
for line in "${summary[@]}"; do printf '  %s\n' "$line"; done
exit $failed
