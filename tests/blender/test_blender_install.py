"""The add-on installs and registers as an extension (zip with wheel) and as a legacy add-on.

Each install runs in a fresh Python process with its own ``BLENDER_USER_RESOURCES``, so it
cannot collide with the copy of the add-on this test session registered from the source tree.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HAS_WHEEL = any((ROOT / "addon" / "space_time_radiosity" / "wheels").glob("sthr-*.whl"))


@pytest.fixture(scope="module")
def packages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, str(ROOT / "scripts" / "build_addon.py"), "--out", str(out)], check=True)
    return {
        "extension": next(p for p in out.glob("space_time_radiosity-*.zip") if not p.name.endswith("-legacy.zip")),
        "legacy": next(out.glob("*-legacy.zip")),
    }


def _run(script: str, tmp_path: Path) -> str:
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_extension_installs_and_registers(packages: dict[str, Path], tmp_path: Path):
    out = _run(
        f"""
        import bpy, addon_utils
        r = bpy.ops.extensions.package_install_files(filepath={str(packages["extension"])!r},
                                                     repo="user_default", enable_on_install=True)
        assert r == {{'FINISHED'}}, r
        pkg = "bl_ext.user_default.space_time_radiosity"
        assert addon_utils.check(pkg) == (True, True), addon_utils.check(pkg)
        assert hasattr(bpy.types.Scene, "sthr")
        assert bpy.ops.sthr.bake.poll()
        assert bpy.context.scene.sthr.time_basis == "M2"
        if {HAS_WHEEL!r}:
            import sthr
            print("sthr from", sthr.__file__)
            # Bake the startup cube through the installed extension (emission: L = Le/(1-rho) locally).
            for ob in list(bpy.data.objects):
                if ob.type != "MESH":
                    bpy.data.objects.remove(ob)
            sc = bpy.context.scene
            sc.frame_start, sc.frame_end = 1, 2
            assert bpy.ops.sthr.bake() == {{'FINISHED'}}
            cube = bpy.data.objects["Cube"]
            me = cube.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
            assert "sthr_radiance" in me.attributes
            assert bpy.ops.sthr.clear_bake() == {{'FINISHED'}}
            print("BAKED")
        addon_utils.disable(pkg)
        assert not hasattr(bpy.types.Scene, "sthr")
        print("EXTENSION OK")
        """,
        tmp_path,
    )
    assert "EXTENSION OK" in out


def test_legacy_addon_installs_and_registers(packages: dict[str, Path], tmp_path: Path):
    out = _run(
        f"""
        import bpy, addon_utils
        bpy.ops.preferences.addon_install(filepath={str(packages["legacy"])!r}, overwrite=True)
        addon_utils.enable("space_time_radiosity", default_set=True)
        assert addon_utils.check("space_time_radiosity") == (True, True)
        assert hasattr(bpy.types.Scene, "sthr")
        assert bpy.ops.sthr.clear_bake.poll() is False
        if {HAS_WHEEL!r}:
            from space_time_radiosity.native import load_sthr
            print("sthr from", load_sthr().__file__)
        addon_utils.disable("space_time_radiosity")
        assert not hasattr(bpy.types.Scene, "sthr")
        print("LEGACY OK")
        """,
        tmp_path,
    )
    assert "LEGACY OK" in out
