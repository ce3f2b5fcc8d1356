"""Fixtures for the tests of the `sthr` Python module (no Blender needed).

The module must be installed into the interpreter running pytest (``scripts/setup_env.sh``
builds it into ``.venv``); the source tree's ``python/`` directory is not importable on its own
because the compiled extension lives only in the installed package.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

try:
    import sthr  # noqa: F401
except ImportError as exc:  # pragma: no cover - environment problem, not a test failure mode
    raise pytest.UsageError(
        f"cannot import the sthr module ({exc}); run `bash scripts/setup_env.sh` and use "
        "`.venv/bin/python -m pytest tests/python`"
    ) from exc

import scenes  # noqa: E402


@pytest.fixture
def box_arrays():
    """(vertices, face_sizes, face_indices) of the inward-facing unit cube."""
    return scenes.closed_box_arrays()


@pytest.fixture
def identity():
    return np.eye(4)


@pytest.fixture
def box_scene():
    return scenes.closed_box_scene(frames=3)


@pytest.fixture(scope="session")
def large_scene():
    return scenes.large_animated_scene()
