"""Headless Blender tests of the add-on, run with the PyPI ``bpy`` module.

``BLENDER_USER_RESOURCES`` points at a temporary directory *before* ``import bpy`` so that no
user configuration leaks in and installed extensions stay in the sandbox.  The add-on is
imported from the source tree (``addon/``) and registered once per session; every test starts
from an empty scene.

With ``STHR_TEST_EXTENSION=<extension zip>`` the tests run against that zip instead: it is
installed and enabled the way a user installs it (``installed.py``), the ``sthr`` module is the
one its wheel installed, and ``space_time_radiosity`` names the installed package
(``scripts/test_blender_versions.sh`` runs the suite so in every Blender version).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ADDON_PARENT = ROOT / "addon"

_user = tempfile.mkdtemp(prefix="sthr-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _user

bpy = pytest.importorskip("bpy")

if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))

from installed import ENV, install_extension, uninstall_extension  # noqa: E402

EXTENSION_ZIP = os.environ.get(ENV, "")
if EXTENSION_ZIP:
    install_extension(EXTENSION_ZIP)  # registers it, as enabling it in Preferences does
elif str(ADDON_PARENT) not in sys.path:
    sys.path.insert(0, str(ADDON_PARENT))

import space_time_radiosity  # noqa: E402


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs_sthr: needs the native sthr module")
    config.addinivalue_line("markers", "slow: renders or runs several seconds")


@pytest.fixture(scope="session", autouse=True)
def addon_registered():
    """Register the add-on from the source tree (or use the installed extension) for the session."""
    if EXTENSION_ZIP:
        yield space_time_radiosity
        uninstall_extension()
        return
    space_time_radiosity.register()
    yield space_time_radiosity
    space_time_radiosity.unregister()


@pytest.fixture(autouse=True)
def empty_scene(addon_registered):
    """Reset to the startup file, then remove every object and orphan data-block."""
    bpy.ops.wm.read_homefile(app_template="")
    from blender_helpers import clear_scene

    clear_scene()
    yield bpy.context.scene


@pytest.fixture
def sthr():
    """The native solver module, or skip."""
    return pytest.importorskip("sthr")


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The extension zip under test: ``STHR_TEST_EXTENSION``, else built from the tree now."""
    if EXTENSION_ZIP:
        return Path(EXTENSION_ZIP)
    import subprocess

    out = tmp_path_factory.mktemp("dist")
    cmd = [sys.executable, str(ROOT / "scripts" / "build_addon.py"), "--out", str(out), "--no-legacy"]
    subprocess.run(cmd, check=True, capture_output=True)
    return next(out.glob("space_time_radiosity-*.zip"))
