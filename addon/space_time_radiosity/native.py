"""Import of the native solver module ``sthr``.

As an extension, Blender installs the bundled wheel (``wheels/``) into its site-packages.  The
legacy add-on zip cannot install wheels, so ``scripts/build_addon.py`` unpacks the wheel into
``_vendor/`` next to this file, which is put on ``sys.path`` only if ``sthr`` is not importable.
"""

from __future__ import annotations

import importlib
import os
import sys
from types import ModuleType

__all__ = ["load_sthr"]

_VENDOR = os.path.join(os.path.dirname(__file__), "_vendor")


def load_sthr() -> ModuleType:
    """Return the ``sthr`` module, raising ``ImportError`` with a helpful message."""
    try:
        return importlib.import_module("sthr")
    except ImportError:
        if os.path.isdir(_VENDOR) and _VENDOR not in sys.path:
            sys.path.append(_VENDOR)
            try:
                return importlib.import_module("sthr")
            except ImportError:
                pass
        raise ImportError(
            "the sthr solver module is not installed; install the add-on as an extension "
            "(with its wheel) or build it with scripts/build_addon.py"
        ) from None
