# Release: the sthr wheel for every platform Blender runs on, one extension zip per platform,
# and the tests of each zip in the Blender versions it claims.
#
#   wheels     maturin (PyO3/maturin-action), one abi3 wheel (cp311-abi3, Blender 4.2+ runs
#              Python 3.11) per platform, each built natively on its runner
#   extension  scripts/build_addon.py --split-platforms with Blender's own extension tool (from
#              bpy 5.0.1): one extension zip and one legacy zip per platform, the manifest's
#              platforms and wheels filled from the wheels built, every zip validated
#              (`blender --command extension validate`)
#   test       per platform and Blender version: install the platform's zip with bpy's Install
#              from Disk and run the smoke and packaging tests against the installed copy (they
#              gate the release), then the whole headless suite (reported, not gating)
#   publish    on a v* tag: a GitHub release with the zips and wheels
#
# Run by hand with "Run workflow" (workflow_dispatch) for a dry run without publishing. Which
# parts of this were run on the project's own Linux machines is in the README ("Blender
# versions and platforms").
name: release

on:
  push:
    tags: ["v*"]
  workflow_dispatch:

permissions:
  contents: read

env:
  PYTHON_VERSION: "3.11"
  MATURIN_VERSION: "v1.16.0"
  NUMPY: "numpy==1.26.4"
  PYTEST: "pytest==9.2.0"
  USD: "usd-core==26.11"
  # Linux libraries the bpy wheel loads (as scripts/setup_env.sh installs them).
  BPY_APT: libx11-6 libxfixes3 libxi6 libxrender1 libxkbcommon0 libsm6 libgl1 libegl1 libegl-mesa0

jobs:
  wheels:
    name: wheel ${{ matrix.platform }}
    runs-on: ${{ matrix.runner }}
    timeout-minutes: 60
    strategy:
      fail-fast: false
      matrix:
        include:
          - platform: linux-x64
            runner: ubuntu-24.04
            target: x86_64-unknown-linux-gnu
          - platform: linux-arm64
            runner: ubuntu-24.04-arm
            target: aarch64-unknown-linux-gnu
          - platform: windows-x64
            runner: windows-2022
            target: x86_64-pc-windows-msvc
          - platform: macos-arm64
            runner: macos-14
            target: aarch64-apple-darwin
          - platform: macos-x64
            runner: macos-15-intel
            target: x86_64-apple-darwin
    steps:
      - uses: actions/checkout@v5
      - uses: actions/setup-python@v6
        with:
          python-version: ${{ env.PYTHON_VERSION }}
      - name: build the abi3 wheel
        uses: PyO3/maturin-action@v1
        with:
          maturin-version: ${{ env.MATURIN_VERSION }}
          target: ${{ matrix.target }}
          # Blender's Linux builds need glibc 2.28; ignored off Linux.
          manylinux: "2_28"
          args: --release --locked --out wheels
      - name: the wheel's tag is the platform's
        shell: bash
        run: >
          python scripts/build_addon.py --wheels wheels --out wheel-check --no-blender-builder --no-legacy
          --expect-platforms ${{ matrix.platform }}
      - uses: actions/upload-artifact@v6
        with:
          name: wheel-${{ matrix.platform }}
          path: wheels/*.whl
          if-no-files-found: error

  extension:
    name: extension zips
    needs: wheels
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v5
      - uses: actions/setup-python@v6
        with:
          python-version: ${{ env.PYTHON_VERSION }}
      - uses: actions/download-artifact@v7
        with:
          pattern: wheel-*
          path: wheels
          merge-multiple: true
      - name: system libraries for bpy
        run: sudo apt-get update -qq && sudo apt-get install -y -qq --no-install-recommends $BPY_APT
      - name: Blender's extension tool (bpy 5.0.1)
        run: python -m pip install "bpy==5.0.1" "$NUMPY" "$PYTEST"
      - name: one extension zip per platform (extension build --split-platforms, validated)
        run: >
          python scripts/build_addon.py --wheels wheels --out dist --split-platforms
          --expect-platforms linux-x64,linux-arm64,macos-arm64,macos-x64,windows-x64
      - name: packaging tests on the built zips
        run: |
          export STHR_TEST_EXTENSION="$(ls dist/space_time_radiosity-*-linux_x64.zip)"
          python -m pytest -q tests/blender/test_blender_packaging.py
      - uses: actions/upload-artifact@v6
        with:
          name: extensions
          path: dist/*.zip
          if-no-files-found: error

  test:
    name: test ${{ matrix.platform }} Blender ${{ matrix.blender }}
    needs: extension
    runs-on: ${{ matrix.runner }}
    timeout-minutes: 60
    strategy:
      fail-fast: false
      matrix:
        platform: [linux-x64, windows-x64, macos-arm64, macos-x64]
        blender: ["4.2.23", "4.5.17", "5.0.1"]
        include:
          - platform: linux-x64
            runner: ubuntu-24.04
          - platform: windows-x64
            runner: windows-2022
          - platform: macos-arm64
            runner: macos-14
          - platform: macos-x64
            runner: macos-15-intel
        exclude:
          # Blender 5.0 has no Intel macOS build (PyPI's bpy 5.0.1 has no macosx x86_64 wheel).
          - platform: macos-x64
            blender: "5.0.1"
        # linux-arm64: PyPI has no bpy wheel for Linux on ARM, so its zip is built and validated
        # (extension job) but not run.
    defaults:
      run:
        shell: bash
    steps:
      - uses: actions/checkout@v5
      - uses: actions/setup-python@v6
        with:
          python-version: ${{ env.PYTHON_VERSION }}
      - uses: actions/download-artifact@v7
        with:
          name: extensions
          path: dist
      - name: system libraries for bpy
        if: runner.os == 'Linux'
        run: sudo apt-get update -qq && sudo apt-get install -y -qq --no-install-recommends $BPY_APT
      - name: bpy ${{ matrix.blender }}
        run: python -m pip install "bpy==${{ matrix.blender }}" "$NUMPY" "$PYTEST" "$USD"
      - name: the platform's zip
        id: zip
        run: |
          suffix="$(echo '${{ matrix.platform }}' | tr - _)"
          echo "path=$(ls dist/space_time_radiosity-*-"$suffix".zip)" >> "$GITHUB_OUTPUT"
      - name: smoke and packaging tests (install, register, bake, play back, Clear Bake, validate)
        env:
          STHR_TEST_EXTENSION: ${{ steps.zip.outputs.path }}
        run: python -m pytest -q tests/blender/test_blender_smoke.py tests/blender/test_blender_packaging.py
      - name: the whole headless suite against the installed zip (reported, not gating)
        continue-on-error: true
        env:
          STHR_TEST_EXTENSION: ${{ steps.zip.outputs.path }}
        run: python -m pytest -q tests/blender

  publish:
    name: publish
    if: startsWith(github.ref, 'refs/tags/v')
    needs: [wheels, extension, test]
    runs-on: ubuntu-24.04
    permissions:
      contents: write
    steps:
      - uses: actions/download-artifact@v7
        with:
          path: artifacts
      - name: GitHub release with the extension zips and wheels
        env:
          GH_TOKEN: ${{ github.token }}
        run: >
          gh release create "$GITHUB_REF_NAME" --repo "$GITHUB_REPOSITORY" --title "$GITHUB_REF_NAME" --generate-notes
          artifacts/extensions/*.zip artifacts/wheel-*/*.whl
