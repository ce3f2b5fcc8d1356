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
KNOWN_MISSES: dict[str, str] = {
    "add_shader": (
        "Panel (open, so two-sided under Surfaces: Automatic) bakes to the sum of what both its sides "
        "reflect: mean 7.404 against Cycles' 6.505 (front side), ratio 1.138; the room is within (1.010)"
    ),
    "principled": (
        "Room ratio 0.889 (1.073 against Cycles' 1.206), tolerance 0.053; the rug on its floor is "
        "within (1.004); the same room of Diffuse BSDF walls measures 0.931 at DEFAULT, 1.010 at PRODUCTION"
    ),
    "keyframed": (
        "as add_shader, the two-sided Panel: ratio 1.139 at frame 1, 1.106 at frame 9; the room 1.068 "
        "at frame 1 (first frame of the range), 1.006 at frame 9"
    ),
}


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
