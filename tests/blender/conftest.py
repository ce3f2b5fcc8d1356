"""Headless Blender tests of the add-on, run with the PyPI ``bpy`` module.

``BLENDER_USER_RESOURCES`` points at a temporary directory *before* ``import bpy`` so that no
user configuration leaks in and installed extensions stay in the sandbox.  The add-on is
imported from the source tree (``addon/``) and registered once per session; every test starts
from an empty scene.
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

if str(ADDON_PARENT) not in sys.path:
    sys.path.insert(0, str(ADDON_PARENT))
if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))

import space_time_radiosity  # noqa: E402


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs_sthr: needs the native sthr module")
    config.addinivalue_line("markers", "slow: renders or runs several seconds")


@pytest.fixture(scope="session", autouse=True)
def addon_registered():
    """Register the add-on from the source tree for the whole session."""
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
