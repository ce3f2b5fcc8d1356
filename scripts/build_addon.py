#!/usr/bin/env python3
"""Build the Space-Time Radiosity add-on packages.

Produces, in ``--out`` (default ``dist/``):

* ``space_time_radiosity-<version>.zip`` — a Blender 4.2+ extension whose
  ``blender_manifest.toml`` lists every ``sthr`` wheel found in ``--wheels`` (default
  ``addon/space_time_radiosity/wheels/``) and whose ``platforms`` are the Blender platforms of
  those wheels' tags.  With ``--split-platforms``, instead one
  ``space_time_radiosity-<version>-<platform>.zip`` per platform (``linux_x64``,
  ``windows_x64``, ``macos_arm64`` …), each with only that platform's wheel, as Blender's
  ``extension build --split-platforms`` makes them (and names them).  When the ``bpy`` module
  is importable, Blender's own extension tool (``bl_pkg/cli/blender_ext.py``, what
  ``blender --command extension`` runs) validates the staged add-on and builds the zips;
  otherwise they are written directly, with the manifest's ``platforms`` and ``wheels`` set
  to that platform's.
* ``space_time_radiosity-<version>[-<platform>]-legacy.zip`` — the same add-on for Blender's
  legacy "Install add-on" path (``bl_info``), with the wheel's contents unpacked into
  ``_vendor/`` because legacy installs do not process wheels: one per platform (the compiled
  modules of two platforms would overwrite each other), so without ``--split-platforms`` only
  when the wheels are for one platform.

Usage: ``python scripts/build_addon.py [--out DIR] [--wheels DIR] [--split-platforms]
[--in-place] [--no-blender-builder] [--no-legacy]``.  ``--in-place`` also rewrites the source
manifest's ``wheels`` and ``platforms`` (for developing from the tree).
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

#: The platforms the release builds (``.github/workflows/release.yml``), in Blender's names.
RELEASE_PLATFORMS = ("linux-x64", "linux-arm64", "macos-arm64", "macos-x64", "windows-x64")

#: Wheel platform tag (operating system part) → Blender's operating system name.
_SYSTEMS = {"manylinux": "linux", "musllinux": "linux", "linux": "linux", "macosx": "macos", "win": "windows"}
#: Wheel platform tag (machine part) → Blender's machine name.
_MACHINES = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64", "arm64": "arm64"}


def tag_platforms(tag: str) -> list[str]:
    """Blender platforms (``linux-x64`` …) of one wheel platform tag, like Blender's builder:
    ``manylinux_2_28_x86_64`` → linux-x64, ``win_amd64`` → windows-x64, ``macosx_11_0_arm64`` →
    macos-arm64, ``macosx_10_12_universal2`` → macos-arm64 and macos-x64."""
    head, _, tail = tag.partition("_")
    system = _SYSTEMS.get(head.rstrip("0123456789"))  # manylinux2014 → manylinux
    if system is None or not tail:
        raise ValueError(f"unknown platform tag {tag!r}")
    if system == "macos" and tail.endswith("universal2"):
        return ["macos-arm64", "macos-x64"]
    for suffix, machine in _MACHINES.items():
        if tail == suffix or tail.endswith("_" + suffix):
            return [f"{system}-{machine}"]
    raise ValueError(f"unknown machine in platform tag {tag!r}")


def wheel_platforms(wheel: Path) -> list[str]:
    """Blender platforms of a wheel, from its PEP 427 file name (compressed tag sets included)."""
    parts = wheel.name[: -len(".whl")].split("-")
    if not wheel.name.endswith(".whl") or len(parts) < 5:
        raise SystemExit(f"not a wheel file name: {wheel.name}")
    try:
        found = {p for tag in parts[-1].split(".") for p in tag_platforms(tag)}
    except ValueError as exc:
        raise SystemExit(f"wheel {wheel.name}: {exc}") from None
    return sorted(found)


def wheels_for(wheels: list[Path], platform: str) -> list[Path]:
    return [w for w in wheels if platform in wheel_platforms(w)]


def manifest_version(text: str) -> str:
    m = re.search(r'^version\s*=\s*"([^"]+)"', text, re.M)
    if not m:
        raise SystemExit("blender_manifest.toml has no version")
    return m.group(1)


def _toml_list(items: list[str]) -> str:
    return "[" + ", ".join(f'"{i}"' for i in items) + "]"


def fill_manifest(text: str, wheels: list[Path], platforms: list[str] | None = None) -> str:
    """The manifest text with ``wheels`` set to ``wheels`` and ``platforms`` to ``platforms``
    (default: the platforms of the wheels; left as it is when there are no wheels)."""
    listed = _toml_list([f"./wheels/{w.name}" for w in wheels])
    text, n = re.subn(r"^wheels\s*=\s*\[[^\]]*\]", f"wheels = {listed}", text, flags=re.M)
    if n != 1:
        raise SystemExit("blender_manifest.toml needs one top-level 'wheels = [...]' line")
    if platforms is None and wheels:
        platforms = sorted({p for w in wheels for p in wheel_platforms(w)})
    if platforms:
        text, n = re.subn(r"^platforms\s*=\s*\[[^\]]*\]", f"platforms = {_toml_list(platforms)}", text, flags=re.M)
        if n != 1:
            raise SystemExit("blender_manifest.toml needs one top-level 'platforms = [...]' line")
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
    """Copy the add-on into ``staging/PACKAGE`` with ``wheels`` and a filled manifest."""
    dst = staging / PACKAGE
    for f in source_files(SOURCE):
        rel = f.relative_to(SOURCE)
        if rel.parts[0] == "wheels":
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dst / rel)
    (dst / "wheels").mkdir(exist_ok=True)
    for w in wheels:
        shutil.copy2(w, dst / "wheels" / w.name)
    manifest = dst / "blender_manifest.toml"
    manifest.write_text(fill_manifest(manifest.read_text(encoding="utf-8"), wheels), encoding="utf-8")
    return dst


def _zip_tree(tree: Path, target: Path, manifest_text: str | None = None, skip: set[str] | None = None) -> None:
    """Zip ``tree`` (root-relative names, ``/`` separators); optionally replace the manifest."""
    skip = skip or set()
    tmp = target.with_name(f".{target.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in source_files(tree):
            name = f.relative_to(tree).as_posix()
            if name in skip:
                continue
            if manifest_text is not None and name == "blender_manifest.toml":
                zf.writestr(name, manifest_text)
            else:
                zf.write(f, name)
    tmp.replace(target)  # replaces an existing zip on Windows too


def build_extensions(
    staged: Path, wheels: list[Path], out: Path, version: str, split: bool, use_blender: bool
) -> dict[str, Path]:
    """The extension zip(s): {platform or "": path}."""
    platforms = sorted({p for w in wheels for p in wheel_platforms(w)}) if split else []
    if split and not wheels:
        raise SystemExit("--split-platforms needs wheels")
    targets = {p: out / f"{PACKAGE}-{version}-{p.replace('-', '_')}.zip" for p in platforms} or {
        "": out / f"{PACKAGE}-{version}.zip"
    }
    for t in targets.values():
        t.unlink(missing_ok=True)
    cli = blender_ext_cli() if use_blender else None
    if cli is not None:
        subprocess.run([sys.executable, str(cli), "validate", str(staged)], check=True)
        cmd = [sys.executable, str(cli), "build", "--source-dir", str(staged)]
        if split:
            cmd += ["--split-platforms", "--output-dir", str(out)]
        else:
            cmd += ["--output-filepath", str(targets[""])]
        subprocess.run(cmd, check=True)
        missing = [str(t) for t in targets.values() if not t.is_file()]
        if missing:
            raise SystemExit(f"Blender's builder did not write {', '.join(missing)}")
        for t in targets.values():  # what `blender --command extension validate <zip>` checks
            subprocess.run([sys.executable, str(cli), "validate", str(t)], check=True)
        return targets
    manifest = (staged / "blender_manifest.toml").read_text(encoding="utf-8")
    for platform, target in targets.items():
        if not platform:
            _zip_tree(staged, target)
            continue
        mine = wheels_for(wheels, platform)
        others = {f"wheels/{w.name}" for w in wheels if w not in mine}
        _zip_tree(staged, target, fill_manifest(manifest, mine, [platform]), skip=others)
    return targets


def build_legacy(staged: Path, wheels: list[Path], target: Path) -> Path:
    target.unlink(missing_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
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
    tmp.replace(target)
    return target


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "dist", help="output directory (default: dist/)")
    ap.add_argument("--wheels", type=Path, default=SOURCE / "wheels", help="folder of the sthr wheels to bundle")
    ap.add_argument("--split-platforms", action="store_true", help="one extension (and legacy) zip per platform")
    ap.add_argument("--in-place", action="store_true", help="also fill the source manifest's wheels list")
    ap.add_argument("--no-blender-builder", action="store_true", help="zip directly, without Blender's builder")
    ap.add_argument("--no-legacy", action="store_true", help="do not build the legacy add-on zip")
    ap.add_argument(
        "--expect-platforms",
        default="",
        help="comma-separated Blender platforms the wheels must cover exactly (the release's check)",
    )
    args = ap.parse_args(argv)

    wheels = sorted(args.wheels.glob("sthr-*.whl"))
    if not wheels:
        print(f"warning: no sthr wheel in {args.wheels}; the packages will lack the solver", file=sys.stderr)
    covered = sorted({p for w in wheels for p in wheel_platforms(w)})  # fails on an unknown tag
    if args.expect_platforms:
        expected = sorted(p.strip() for p in args.expect_platforms.split(",") if p.strip())
        if covered != expected:
            raise SystemExit(f"the wheels cover {covered or 'no platform'}, expected {expected}")
    manifest_src = SOURCE / "blender_manifest.toml"
    version = manifest_version(manifest_src.read_text(encoding="utf-8"))
    if args.in_place:
        manifest_src.write_text(fill_manifest(manifest_src.read_text(encoding="utf-8"), wheels), encoding="utf-8")
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    built: list[Path] = []
    with tempfile.TemporaryDirectory(prefix="sthr-addon-") as tmp:
        staged = stage(wheels, Path(tmp))
        extensions = build_extensions(staged, wheels, out, version, args.split_platforms, not args.no_blender_builder)
        built += extensions.values()
        if not args.no_legacy:
            for platform in extensions:
                if platform:
                    target = out / f"{PACKAGE}-{version}-{platform.replace('-', '_')}-legacy.zip"
                    built.append(build_legacy(staged, wheels_for(wheels, platform), target))
                elif len(covered) <= 1:
                    built.append(build_legacy(staged, wheels, out / f"{PACKAGE}-{version}-legacy.zip"))
                else:
                    print("warning: wheels of several platforms: no legacy zip without --split-platforms", file=sys.stderr)
    for path in built:
        print(f"{path}  ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
