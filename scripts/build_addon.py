#!/usr/bin/env python3
"""Build the Space-Time Radiosity add-on packages.

Produces, in ``--out`` (default ``dist/``):

* ``space_time_radiosity-<version>.zip`` — a Blender 4.2+ extension whose
  ``blender_manifest.toml`` lists every wheel found in ``addon/space_time_radiosity/wheels/``
  (and whose ``platforms`` follow the wheels' platform tags).  When the ``bpy`` module is
  importable, Blender's own extension builder (``bl_pkg/cli/blender_ext.py``) validates and
  builds it; otherwise the zip is written directly.
* ``space_time_radiosity-<version>-legacy.zip`` — the same add-on for Blender's legacy
  "Install add-on" path (``bl_info``), with the wheels' contents unpacked into ``_vendor/``
  because legacy installs do not process wheels.

Usage: ``python scripts/build_addon.py [--out DIR] [--in-place] [--no-blender-builder]``.
``--in-place`` also rewrites the source manifest's ``wheels`` list (for developing from the tree).
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "space_time_radiosity"
SOURCE = ROOT / "addon" / PACKAGE
EXCLUDE_DIRS = {"__pycache__", "_vendor", ".git"}
EXCLUDE_SUFFIXES = {".pyc", ".zip"}

#: Wheel platform tag → Blender platform name.
PLATFORMS = {
    "x86_64": ("linux", "linux-x64"),
    "aarch64": ("linux", "linux-arm64"),
    "win_amd64": ("win", "windows-x64"),
    "win_arm64": ("win", "windows-arm64"),
}


def wheel_platform(wheel: Path) -> str:
    """Blender platform (``linux-x64`` …) of a wheel, from its PEP 427 platform tag."""
    tag = wheel.stem.split("-")[-1]
    if tag.startswith("macosx"):
        return "macos-arm64" if tag.endswith("arm64") else "macos-x64"
    for suffix, (_os, name) in PLATFORMS.items():
        if tag.endswith(suffix):
            return name
    raise SystemExit(f"unknown platform tag in wheel {wheel.name}")


def manifest_version(text: str) -> str:
    m = re.search(r'^version\s*=\s*"([^"]+)"', text, re.M)
    if not m:
        raise SystemExit("blender_manifest.toml has no version")
    return m.group(1)


def fill_manifest(text: str, wheels: list[Path]) -> str:
    """The manifest text with its ``wheels`` and ``platforms`` lists set from ``wheels``."""
    listed = ", ".join(f'"./wheels/{w.name}"' for w in wheels)
    text = re.sub(r"^wheels\s*=\s*\[[^\]]*\]", f"wheels = [{listed}]", text, flags=re.M)
    if wheels:
        platforms = sorted({wheel_platform(w) for w in wheels})
        text = re.sub(
            r"^platforms\s*=\s*\[[^\]]*\]",
            "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
            text,
            flags=re.M,
        )
    return text


def source_files(src: Path) -> list[Path]:
    out = []
    for p in sorted(src.rglob("*")):
        rel = p.relative_to(src)
        if any(part in EXCLUDE_DIRS for part in rel.parts) or p.suffix in EXCLUDE_SUFFIXES or p.is_dir():
            continue
        out.append(p)
    return out


def blender_ext_cli() -> Path | None:
    """Path of Blender's extension CLI inside the bpy wheel, if bpy is installed."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        return None
    for base in spec.submodule_search_locations:
        hits = sorted(Path(base).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return hits[-1]
    return None


def stage(wheels: list[Path], staging: Path) -> Path:
    """Copy the add-on into ``staging/PACKAGE`` with a filled manifest."""
    dst = staging / PACKAGE
    for f in source_files(SOURCE):
        rel = f.relative_to(SOURCE)
        if rel.parts[0] == "wheels" and f not in wheels:
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dst / rel)
    manifest = dst / "blender_manifest.toml"
    manifest.write_text(fill_manifest(manifest.read_text(), wheels))
    return dst


def build_extension(staged: Path, out: Path, version: str, use_blender: bool) -> Path:
    target = out / f"{PACKAGE}-{version}.zip"
    target.unlink(missing_ok=True)
    cli = blender_ext_cli() if use_blender else None
    if cli is not None:
        subprocess.run([sys.executable, str(cli), "validate", str(staged)], check=True)
        subprocess.run(
            [sys.executable, str(cli), "build", "--source-dir", str(staged), "--output-filepath", str(target)],
            check=True,
        )
        return target
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in source_files(staged):
            zf.write(f, f.relative_to(staged).as_posix())
    return target


def build_legacy(staged: Path, wheels: list[Path], out: Path, version: str) -> Path:
    target = out / f"{PACKAGE}-{version}-legacy.zip"
    target.unlink(missing_ok=True)
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in source_files(staged):
            rel = f.relative_to(staged)
            if rel.parts[0] == "wheels" or rel.name == "blender_manifest.toml":
                continue
            zf.write(f, f"{PACKAGE}/{rel.as_posix()}")
        for wheel in wheels:
            with zipfile.ZipFile(wheel) as wz:
                for info in wz.infolist():
                    if info.is_dir() or ".dist-info/" in info.filename:
                        continue
                    zf.writestr(f"{PACKAGE}/_vendor/{info.filename}", wz.read(info))
    return target


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "dist", help="output directory (default: dist/)")
    ap.add_argument("--in-place", action="store_true", help="also fill the source manifest's wheels list")
    ap.add_argument("--no-blender-builder", action="store_true", help="zip directly, without Blender's builder")
    args = ap.parse_args(argv)

    wheels = sorted((SOURCE / "wheels").glob("sthr-*.whl"))
    if not wheels:
        print(f"warning: no sthr wheel in {SOURCE / 'wheels'}; the packages will lack the solver", file=sys.stderr)
    manifest_src = SOURCE / "blender_manifest.toml"
    version = manifest_version(manifest_src.read_text())
    if args.in_place:
        manifest_src.write_text(fill_manifest(manifest_src.read_text(), wheels))
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="sthr-addon-") as tmp:
        staged = stage(wheels, Path(tmp))
        ext = build_extension(staged, args.out.resolve(), version, not args.no_blender_builder)
        legacy = build_legacy(staged, wheels, args.out.resolve(), version)
    for path in (ext, legacy):
        print(f"{path}  ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
