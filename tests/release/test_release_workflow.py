"""The release workflow (.github/workflows/release.yml), checked as far as this machine can.

It cannot run here (no Windows or macOS, no GitHub runner), so these tests check what can be:
the file is valid YAML and passes actionlint (workflow syntax, expressions, known actions'
inputs); its wheel matrix builds exactly the release platforms of ``scripts/build_addon.py``
with a Rust target of the same system and machine; its test matrix covers every platform that
has a bpy wheel in each Blender version of ``scripts/test_blender_versions.sh``, with the same
package pins; and a dry run of its own packaging commands, on fake wheels named as maturin
names them for each target, writes one validated zip per platform with that platform's
manifest.  What only GitHub can show (the runners exist, maturin builds on them, bpy runs on
Windows and macOS) is listed in the README.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
WORKFLOW = ROOT / ".github" / "workflows" / "release.yml"
sys.path.insert(0, str(ROOT / "scripts"))
import build_addon  # noqa: E402

#: The platform tag maturin gives an abi3 wheel for each Rust target (manylinux 2_28 on Linux,
#: its default macOS deployment targets: 10.12 on Intel, 11.0 on Apple silicon).
MATURIN_TAGS = {
    "x86_64-unknown-linux-gnu": "manylinux_2_28_x86_64",
    "aarch64-unknown-linux-gnu": "manylinux_2_28_aarch64",
    "x86_64-pc-windows-msvc": "win_amd64",
    "aarch64-apple-darwin": "macosx_11_0_arm64",
    "x86_64-apple-darwin": "macosx_10_12_x86_64",
}
#: Platforms without a bpy wheel on PyPI for a Blender version (so the workflow cannot test them).
NO_BPY = {("linux-arm64", v) for v in ("4.2.23", "4.5.17", "5.0.1")} | {("macos-x64", "5.0.1")}


@pytest.fixture(scope="module")
def workflow() -> dict:
    data = yaml.safe_load(WORKFLOW.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _job(workflow: dict, name: str) -> dict:
    assert name in workflow["jobs"], sorted(workflow["jobs"])
    return workflow["jobs"][name]


def _expand(matrix: dict) -> list[dict]:
    """GitHub's matrix expansion: the product of the lists minus ``exclude``; each ``include``
    entry is merged into every such combination whose original values it does not change, or,
    agreeing with none, becomes a combination of its own."""
    axes = {k: v for k, v in matrix.items() if k not in ("include", "exclude")}
    combos = [dict(zip(axes, values)) for values in itertools.product(*axes.values())] if axes else []
    for ex in matrix.get("exclude", []):
        combos = [c for c in combos if any(c.get(k) != v for k, v in ex.items())]
    extra = []
    for inc in matrix.get("include", []):
        matched = [c for c in combos if all(c[k] == v for k, v in inc.items() if k in axes)]
        for c in matched:
            c.update(inc)
        if not matched:
            extra.append(dict(inc))
    return combos + extra


def _step(job: dict, name_part: str) -> dict:
    hits = [s for s in job["steps"] if name_part in s.get("name", "")]
    assert len(hits) == 1, [s.get("name") for s in job["steps"]]
    return hits[0]


def _script_default_versions() -> list[str]:
    text = (ROOT / "scripts" / "test_blender_versions.sh").read_text(encoding="utf-8")
    m = re.search(r"^DEFAULT_VERSIONS=\(([^)]*)\)", text, re.M)
    assert m
    return m.group(1).split()


def test_actionlint_passes():
    exe = shutil.which("actionlint") or str(Path(sys.executable).with_name("actionlint"))
    assert os.path.exists(exe), "actionlint is not installed (scripts/setup_env.sh installs it into .venv)"
    proc = subprocess.run([exe, "-no-color", str(WORKFLOW)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_triggers_and_permissions(workflow: dict):
    on = workflow.get("on", workflow.get(True))  # YAML 1.1 reads a bare `on` key as True
    assert set(on) == {"push", "workflow_dispatch"} and on["push"]["tags"] == ["v*"]
    assert workflow["permissions"] == {"contents": "read"}
    publish = _job(workflow, "publish")
    assert publish["permissions"] == {"contents": "write"}
    assert "refs/tags/v" in publish["if"] and set(publish["needs"]) == {"wheels", "extension", "test"}


def test_wheel_matrix_builds_every_release_platform(workflow: dict):
    combos = _expand(_job(workflow, "wheels")["strategy"]["matrix"])
    assert sorted(c["platform"] for c in combos) == sorted(build_addon.RELEASE_PLATFORMS)
    for c in combos:
        tag = MATURIN_TAGS[c["target"]]
        assert build_addon.tag_platforms(tag) == [c["platform"]], c
        system = c["platform"].split("-")[0]
        assert {"linux": "ubuntu", "windows": "windows", "macos": "macos"}[system] in c["runner"], c
        if c["platform"] == "linux-arm64":
            assert c["runner"].endswith("-arm")
        if c["platform"] == "macos-x64":
            assert "intel" in c["runner"]  # GitHub's standard macos-1x runners are Apple silicon
    build = _step(_job(workflow, "wheels"), "build the abi3 wheel")
    assert build["uses"].startswith("PyO3/maturin-action@")
    assert "--release" in build["with"]["args"] and build["with"]["manylinux"] == "2_28"


def test_extension_job_expects_every_platform(workflow: dict):
    run = _step(_job(workflow, "extension"), "one extension zip per platform")["run"]
    m = re.search(r"--expect-platforms (\S+)", run)
    assert m and sorted(m.group(1).split(",")) == sorted(build_addon.RELEASE_PLATFORMS)
    assert "--split-platforms" in run


def test_test_matrix_covers_every_platform_and_version_with_a_bpy(workflow: dict):
    job = _job(workflow, "test")
    combos = _expand(job["strategy"]["matrix"])
    got = {(c["platform"], c["blender"]) for c in combos}
    versions = _script_default_versions()
    want = {(p, v) for p in build_addon.RELEASE_PLATFORMS for v in versions} - NO_BPY
    assert got == want
    assert all(c.get("runner") for c in combos), combos
    smoke = _step(job, "smoke and packaging tests")
    assert "test_blender_smoke.py" in smoke["run"] and "STHR_TEST_EXTENSION" in smoke["env"]
    assert "continue-on-error" not in smoke  # the smoke test gates the release


def test_pins_match_the_version_script(workflow: dict):
    script = (ROOT / "scripts" / "test_blender_versions.sh").read_text(encoding="utf-8")
    env = workflow["env"]
    assert f'PYTEST="{env["PYTEST"]}"' in script and f'USD="{env["USD"]}"' in script
    assert env["NUMPY"] == "numpy==1.26.4" and '"1.26.4"' in script
    setup = (ROOT / "scripts" / "setup_env.sh").read_text(encoding="utf-8")
    assert f'"maturin=={env["MATURIN_VERSION"].lstrip("v")}"' in setup


def _run_step(run: str, cwd: Path, **subst: str) -> subprocess.CompletedProcess:
    """Run a step's ``python scripts/build_addon.py …`` line here (folded YAML: one line)."""
    cmd = run.strip()
    for k, v in subst.items():
        cmd = cmd.replace("${{ " + k + " }}", v)
    assert cmd.startswith("python scripts/build_addon.py "), cmd
    args = cmd.split()[2:]
    script = str(ROOT / "scripts" / "build_addon.py")
    return subprocess.run([sys.executable, script, *args], cwd=cwd, capture_output=True, text=True)


def _fake_wheel(folder: Path, tag: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"sthr-0.1.0-cp311-abi3-{tag}.whl"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("sthr/__init__.py", "")
        zf.writestr("sthr-0.1.0.dist-info/WHEEL", f"Wheel-Version: 1.0\nTag: cp311-abi3-{tag}\n")
    return path


def test_dry_run_of_the_wheel_check_step(workflow: dict, tmp_path: Path):
    run = _step(_job(workflow, "wheels"), "the wheel's tag is the platform's")["run"]
    combos = _expand(_job(workflow, "wheels")["strategy"]["matrix"])
    for c in combos:
        work = tmp_path / c["platform"]
        _fake_wheel(work / "wheels", MATURIN_TAGS[c["target"]])
        proc = _run_step(run, work, **{"matrix.platform": c["platform"]})
        assert proc.returncode == 0, proc.stdout + proc.stderr
    # A wheel of another platform fails the step.
    work = tmp_path / "wrong"
    _fake_wheel(work / "wheels", "win_amd64")
    assert _run_step(run, work, **{"matrix.platform": "linux-x64"}).returncode != 0


def test_dry_run_of_the_extension_step(workflow: dict, tmp_path: Path):
    pytest.importorskip("bpy")  # the step uses Blender's builder from bpy, as the workflow does
    run = _step(_job(workflow, "extension"), "one extension zip per platform")["run"]
    wheels = {}
    for c in _expand(_job(workflow, "wheels")["strategy"]["matrix"]):
        wheels[c["platform"]] = _fake_wheel(tmp_path / "wheels", MATURIN_TAGS[c["target"]])
    proc = _run_step(run, tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = sorted(p.name for p in (tmp_path / "dist").glob("*.zip") if not p.name.endswith("-legacy.zip"))
    assert zips == sorted(f"space_time_radiosity-0.1.0-{p.replace('-', '_')}.zip" for p in wheels)
    for platform, wheel in wheels.items():
        with zipfile.ZipFile(tmp_path / "dist" / f"space_time_radiosity-0.1.0-{platform.replace('-', '_')}.zip") as zf:
            manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
            assert [n for n in zf.namelist() if n.startswith("wheels/")] == [f"wheels/{wheel.name}"]
        generated = manifest["build"]["generated"]  # what Blender's split build writes per zip
        assert generated == {"platforms": [platform], "wheels": [f"./wheels/{wheel.name}"]}
        assert sorted(manifest["platforms"]) == sorted(build_addon.RELEASE_PLATFORMS)
