"""Install the built extension zip as a user does, and make the tests use that installed copy.

``install_extension(zip)`` runs Blender's own *Install from Disk*
(``bpy.ops.extensions.package_install_files`` into the ``user_default`` repository, enabled on
install), which installs the bundled ``sthr`` wheel into the extensions' site-packages and
registers the add-on as ``bl_ext.user_default.space_time_radiosity``.  It then imports every
module of that package and puts each one into ``sys.modules`` under its source-tree name too
(``space_time_radiosity.…``), so test code written as ``from space_time_radiosity.blender
import bake_back`` gets the installed module object itself, not a second copy.

``BLENDER_USER_RESOURCES`` must point at a scratch directory before ``import bpy``.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
from types import ModuleType

PACKAGE = "space_time_radiosity"
REPO = "user_default"
INSTALLED = f"bl_ext.{REPO}.{PACKAGE}"

#: Set to the path of an extension zip to run the Blender tests against the installed extension.
ENV = "STHR_TEST_EXTENSION"


def install_extension(zip_path: str) -> ModuleType:
    """Install and enable the extension zip; return the installed package (also aliased)."""
    import addon_utils
    import bpy

    zip_path = os.path.abspath(zip_path)
    if not os.path.isfile(zip_path):
        raise FileNotFoundError(zip_path)
    if PACKAGE in sys.modules and sys.modules[PACKAGE].__name__ != INSTALLED:
        raise RuntimeError("the source-tree add-on is already imported; install the extension first")
    result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo=REPO, enable_on_install=True)
    if result != {"FINISHED"}:
        raise RuntimeError(f"installing {zip_path} returned {result}")
    loaded, enabled = addon_utils.check(INSTALLED)
    if not (loaded and enabled):
        raise RuntimeError(f"{INSTALLED} installed but not enabled: loaded={loaded}, enabled={enabled}")
    pkg = importlib.import_module(INSTALLED)
    for info in pkgutil.walk_packages(pkg.__path__, INSTALLED + "."):
        importlib.import_module(info.name)
    for name, module in list(sys.modules.items()):
        if name == INSTALLED or name.startswith(INSTALLED + "."):
            sys.modules[PACKAGE + name[len(INSTALLED) :]] = module
    return pkg


def uninstall_extension() -> None:
    """Disable the installed extension (its files stay in the scratch user directory)."""
    import addon_utils

    addon_utils.disable(INSTALLED, default_set=True)
