"""The release smoke test: the extension zip installs, registers, bakes a small animated scene,
plays it back (also from the saved file) and Clear Bake restores the file — in the running
Blender version (``scripts/test_blender_versions.sh`` runs it in 4.2, 4.5 and 5.0).

``smoke_bake.py`` does the work in a fresh Python process with its own
``BLENDER_USER_RESOURCES``, so the install cannot meet the add-on this session registered.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import pytest

HERE = Path(__file__).resolve().parent


def _zip_has_wheel(path: Path) -> bool:
    import zipfile

    with zipfile.ZipFile(path) as zf:
        return any(n.startswith("wheels/sthr-") and n.endswith(".whl") for n in zf.namelist())


def test_extension_installs_bakes_plays_back_and_clears(extension_zip: Path, tmp_path: Path):
    if not _zip_has_wheel(extension_zip):
        pytest.skip("the extension zip bundles no sthr wheel (run scripts/setup_env.sh first)")
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    proc = subprocess.run(
        [sys.executable, str(HERE / "smoke_bake.py"), "--zip", str(extension_zip), "--work", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    lines = proc.stdout.splitlines()
    assert "SMOKE OK" in lines, proc.stdout[-4000:]
    info = json.loads(lines[lines.index("SMOKE OK") + 1])
    assert info["blender"].split()[0] == bpy.app.version_string.split()[0]
    print(json.dumps(info))
