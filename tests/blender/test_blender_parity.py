"""Cycles parity, one test per feature row (issue 15, item 7), at low samples.

Each row of ``parity.py`` is baked by Cycles (EMIT + DIFFUSE to vertex colours, ``SPP`` samples,
two seeds) and by the add-on at ``QUALITY``.  Per object and compared frame the test asserts

    |ratio − 1| ≤ 4·σ / mean + ε

where ratio = add-on mean / Cycles mean (Cycles' mean being that of its two bakes), σ is the noise
of one Cycles bake's per-object mean (the larger of |m₁ − m₂|/√2 from the two seeds and the same
σ estimated from the per-vertex differences, √(Σ_v d_v²/2)/V), and ε is the refinement threshold
of the quality preset baked with (``core.settings.QUALITY_PRESETS``).  The 4σ term bounds what
Cycles' own noise can do to the comparison; ε bounds what the add-on's refinement may leave.

Rows whose measured result misses this are marked ``xfail(strict=True)`` with the measured figure
as the reason, so that a fix makes them fail loudly (and the mark is then removed).  The long
version, at higher samples and printing the table, is ``examples/blender/parity.py``; the table
is in ``docs/fidelity.md`` ("Measured against Cycles").
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from blender_helpers import snapshot

import parity

pytestmark = [pytest.mark.needs_sthr, pytest.mark.slow]

SPP = 64
QUALITY = "DEFAULT"

#: Rows that miss the tolerance today, with what was measured (examples/blender/parity.py --spp 1024,
#: add-on at DEFAULT).
KNOWN_MISSES: dict[str, str] = {}


def _row_param(name: str):
    if name in KNOWN_MISSES:
        return pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=KNOWN_MISSES[name]))
    return name


@pytest.mark.parametrize("row", [_row_param(n) for n in parity.ROWS])
def test_row_matches_cycles(empty_scene, row: str):
    results = parity.compare(row, SPP, QUALITY)
    assert results
    for r in results:
        assert np.isfinite(r.ratio), r
    misses = [r for r in results if not r.within_tolerance]
    assert not misses, "\n" + parity.table(misses)


def test_cycles_bake_leaves_the_scene_as_it_was(empty_scene):
    """Cycles' colour attributes are removed and every setting it touched is put back."""
    built = parity.build_world_plane()
    scene = bpy.context.scene
    ob = bpy.data.objects[built.objects[0]]
    ob.select_set(False)
    scene.frame_set(1)
    engine, samples, seed = scene.render.engine, scene.cycles.samples, scene.cycles.seed
    before = snapshot()
    (a, b) = parity.cycles_bake([ob], 1, 4, (3, 4))
    assert a[ob.name].shape == (len(ob.data.vertices), 3)
    assert snapshot() == before
    assert (scene.render.engine, scene.cycles.samples, scene.cycles.seed) == (engine, samples, seed)
    assert not ob.select_get()
    assert parity.ATTR not in ob.data.attributes


def test_addon_bake_puts_its_settings_back(empty_scene):
    """The add-on's bake stays; the quality and frame range it baked with are put back."""
    built = parity.build_world_plane()
    st = bpy.context.scene.sthr
    st.quality, st.use_scene_frame_range = "PREVIEW", True
    ob = bpy.data.objects[built.objects[0]]
    out = parity.addon_bake([ob], (1,), "DEFAULT")
    np.testing.assert_allclose(out[1][ob.name], 0.5 * np.array([0.8, 0.6, 0.4]) * 2.0 * np.ones_like(out[1][ob.name]), rtol=1e-5)
    assert (st.quality, st.use_scene_frame_range) == ("PREVIEW", True)
    assert bpy.context.scene.frame_current == 1


def test_long_version_prints_the_table():
    """``examples/blender/parity.py`` runs the rows asked for and prints one table line per object."""
    script = Path(__file__).resolve().parents[2] / "examples" / "blender" / "parity.py"
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    cmd = [sys.executable, str(script), "--spp", "4", "--quality", "PREVIEW", "--rows", "world,instance"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("| world ") or ln.startswith("| instance ")]
    assert [ln.split("|")[3].strip() for ln in lines] == ["Plane", "Floor"], proc.stdout
    assert "Cycles 4 spp (two seeds), add-on PREVIEW (ε = 0.2)" in proc.stdout
