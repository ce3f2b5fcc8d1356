"""Packaging: ``scripts/build_addon.py`` and Blender's own extension validation.

* The wheel platform tags the release workflow builds map to the Blender platforms that
  Blender's extension tool (``bl_pkg/cli/blender_ext.py``, bundled with ``bpy``) gives them.
* Fed one fake wheel per release platform (what the workflow's wheel jobs produce),
  ``--split-platforms`` writes one extension zip and one legacy zip per platform, each with only
  its platform's wheel, and a manifest whose effective ``platforms`` and ``wheels`` are that
  platform's — with Blender's builder and without it.
* ``blender_ext.py validate`` — what ``blender --command extension validate`` runs — accepts
  the built zip (and each split zip), and rejects a broken one.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import build_addon  # noqa: E402

VERSION = build_addon.manifest_version((build_addon.SOURCE / "blender_manifest.toml").read_text(encoding="utf-8"))

#: The wheel file names the release workflow's maturin builds give (abi3, CPython 3.11+).
RELEASE_WHEEL_TAGS = {
    "linux-x64": "manylinux_2_28_x86_64",
    "linux-arm64": "manylinux_2_28_aarch64",
    "macos-arm64": "macosx_11_0_arm64",
    "macos-x64": "macosx_10_12_x86_64",
    "windows-x64": "win_amd64",
}


def _cli() -> Path:
    cli = build_addon.blender_ext_cli()
    assert cli is not None, "bpy is installed but its bl_pkg extension CLI was not found"
    return cli


def _blender_ext():
    """Blender's extension tool as a module (for its wheel-tag → platform mapping)."""
    spec = importlib.util.spec_from_file_location("blender_ext", _cli())
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def _validate(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(_cli()), "validate", str(path)], capture_output=True, text=True)


def _fake_wheel(folder: Path, tag: str) -> Path:
    """A minimal wheel whose ``sthr/_platform.txt`` names its tag."""
    path = folder / f"sthr-{VERSION}-cp311-abi3-{tag}.whl"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("sthr/__init__.py", "")
        zf.writestr("sthr/_platform.txt", tag)
        info = f"sthr-{VERSION}.dist-info"
        zf.writestr(f"{info}/METADATA", f"Metadata-Version: 2.1\nName: sthr\nVersion: {VERSION}\n")
        zf.writestr(f"{info}/WHEEL", f"Wheel-Version: 1.0\nRoot-Is-Purelib: false\nTag: cp311-abi3-{tag}\n")
        zf.writestr(f"sthr-{VERSION}.dist-info/RECORD", "")
    return path


def _effective(manifest: dict) -> tuple[list[str], list[str]]:
    """platforms and wheels a Blender reads from a manifest ([build.generated] wins)."""
    generated = manifest.get("build", {}).get("generated", {})
    platforms = generated.get("platforms", manifest.get("platforms", []))
    return platforms, generated.get("wheels", manifest.get("wheels", []))


@pytest.mark.parametrize(
    "tag",
    [
        *RELEASE_WHEEL_TAGS.values(),
        "manylinux_2_17_x86_64",
        "manylinux2014_aarch64",
        "musllinux_1_2_x86_64",
        "linux_x86_64",
        "macosx_10_12_universal2",
        "win_arm64",
    ],
)
def test_wheel_tags_map_like_blenders_builder(tag: str):
    ours = build_addon.tag_platforms(tag)
    assert sorted(ours) == sorted(_blender_ext().blender_platforms_from_wheel_platform(tag))


def test_compressed_tag_sets_and_unknown_tags(tmp_path: Path):
    wheel = tmp_path / "sthr-0.1.0-cp311-abi3-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"
    assert build_addon.wheel_platforms(wheel) == ["linux-x64"]
    with pytest.raises(SystemExit, match="unknown"):
        build_addon.wheel_platforms(tmp_path / "sthr-0.1.0-cp311-abi3-plan9_mips.whl")


@pytest.mark.parametrize("builder", ["blender", "direct"])
def test_split_platforms_writes_one_zip_per_platform(tmp_path: Path, builder: str):
    wheels_dir = tmp_path / "wheels"
    wheels_dir.mkdir()
    wheels = {p: _fake_wheel(wheels_dir, tag) for p, tag in RELEASE_WHEEL_TAGS.items()}
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "scripts" / "build_addon.py"), "--out", str(out)]
    cmd += ["--wheels", str(wheels_dir), "--split-platforms"]
    if builder == "direct":
        cmd.append("--no-blender-builder")
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr

    expected = set()
    for platform, wheel in wheels.items():
        suffix = platform.replace("-", "_")
        ext = out / f"space_time_radiosity-{VERSION}-{suffix}.zip"
        legacy = out / f"space_time_radiosity-{VERSION}-{suffix}-legacy.zip"
        expected |= {ext.name, legacy.name}
        with zipfile.ZipFile(ext) as zf:
            names = zf.namelist()
            manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
        assert [n for n in names if n.startswith("wheels/")] == [f"wheels/{wheel.name}"], names
        platforms, listed = _effective(manifest)
        assert platforms == [platform]
        assert listed == [f"./wheels/{wheel.name}"]
        assert manifest["id"] == "space_time_radiosity" and manifest["blender_version_min"] == "4.2.0"
        assert "__init__.py" in names and "blender/compat.py" in names
        check = _validate(ext)
        assert check.returncode == 0, check.stdout + check.stderr
        with zipfile.ZipFile(legacy) as zf:
            assert zf.read("space_time_radiosity/_vendor/sthr/_platform.txt").decode() == RELEASE_WHEEL_TAGS[platform]
            assert not any(n.endswith("blender_manifest.toml") or "/wheels/" in n for n in zf.namelist())
    assert {p.name for p in out.iterdir()} == expected


def test_one_zip_for_all_platforms_lists_every_wheel(tmp_path: Path):
    wheels_dir = tmp_path / "wheels"
    wheels_dir.mkdir()
    for tag in RELEASE_WHEEL_TAGS.values():
        _fake_wheel(wheels_dir, tag)
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "scripts" / "build_addon.py"), "--out", str(out), "--wheels", str(wheels_dir)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "no legacy zip" in proc.stderr  # the compiled modules of two platforms would collide
    (ext,) = out.glob("*.zip")
    with zipfile.ZipFile(ext) as zf:
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
    assert sorted(manifest["platforms"]) == sorted(RELEASE_WHEEL_TAGS)
    assert len(manifest["wheels"]) == len(RELEASE_WHEEL_TAGS)
    assert _validate(ext).returncode == 0


def test_built_extension_passes_blenders_validation(extension_zip: Path):
    proc = _validate(extension_zip)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success" in proc.stdout


def test_built_extension_unpacks_on_case_insensitive_file_systems(extension_zip: Path):
    with zipfile.ZipFile(extension_zip) as zf:
        names = [n for n in zf.namelist() if not n.endswith("/")]
    folded = [n.casefold() for n in names]
    assert len(set(folded)) == len(folded), sorted(n for n in names if folded.count(n.casefold()) > 1)
    assert all("\\" not in n and not n.startswith("/") for n in names)


@pytest.mark.parametrize(
    "old, new",
    [
        ('id = "space_time_radiosity"', 'id = "space time radiosity"'),  # not an identifier
        (f'\nversion = "{VERSION}"', f'\nversion = "v{VERSION}"'),  # not a semantic version
        ('tagline = "Bake animated diffuse global illumination to colour animation"', 'tagline = "Bakes."'),
    ],
)
def test_validation_rejects_a_broken_manifest(extension_zip: Path, tmp_path: Path, old: str, new: str):
    broken = tmp_path / "broken.zip"
    with zipfile.ZipFile(extension_zip) as src, zipfile.ZipFile(broken, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "blender_manifest.toml":
                text = data.decode()
                assert old in text
                data = text.replace(old, new, 1).encode()
            dst.writestr(info, data)
    assert _validate(broken).returncode != 0


def test_in_place_fills_the_source_manifest(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    source = tmp_path / "addon"
    shutil.copytree(build_addon.SOURCE, source, ignore=shutil.ignore_patterns("wheels", "__pycache__"))
    (source / "wheels").mkdir()
    _fake_wheel(source / "wheels", RELEASE_WHEEL_TAGS["windows-x64"])
    _fake_wheel(source / "wheels", RELEASE_WHEEL_TAGS["macos-arm64"])
    monkeypatch.setattr(build_addon, "SOURCE", source)
    assert build_addon.main(["--out", str(tmp_path / "out"), "--in-place", "--no-blender-builder", "--no-legacy"]) == 0
    manifest = tomllib.loads((source / "blender_manifest.toml").read_text(encoding="utf-8"))
    assert manifest["platforms"] == ["macos-arm64", "windows-x64"]
    assert sorted(manifest["wheels"]) == sorted(f"./wheels/{w.name}" for w in (source / "wheels").iterdir())


def test_release_platforms_are_the_tested_tags():
    assert sorted(build_addon.RELEASE_PLATFORMS) == sorted(RELEASE_WHEEL_TAGS)


def test_expect_platforms_catches_a_missing_wheel(tmp_path: Path):
    wheels_dir = tmp_path / "wheels"
    wheels_dir.mkdir()
    for platform, tag in RELEASE_WHEEL_TAGS.items():
        if platform != "macos-x64":
            _fake_wheel(wheels_dir, tag)
    cmd = [sys.executable, str(ROOT / "scripts" / "build_addon.py"), "--out", str(tmp_path / "out")]
    cmd += ["--wheels", str(wheels_dir), "--split-platforms", "--no-blender-builder"]
    cmd += ["--expect-platforms", ",".join(build_addon.RELEASE_PLATFORMS)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode != 0 and "expected" in proc.stderr, proc.stdout + proc.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
