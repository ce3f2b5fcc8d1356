"""The add-on's bpy-free core: units, settings and the corner ↔ loop layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from space_time_radiosity.core import units
from space_time_radiosity.core.mesh import build_face_layout, corner_to_loop_values, face_areas
from space_time_radiosity.core.settings import BakeSettings, order_for, threshold_for


def test_light_units_follow_blender_conventions():
    assert units.point_intensity(4 * math.pi) == pytest.approx(1.0)
    assert units.sun_irradiance(3.0) == 3.0
    assert units.area_light_area("SQUARE", 2.0, 5.0, 1.0, 3.0) == pytest.approx(12.0)
    assert units.area_light_area("RECTANGLE", 2.0, 0.5) == pytest.approx(1.0)
    assert units.area_light_area("DISK", 2.0, 0.0) == pytest.approx(math.pi)
    assert units.area_light_radiance(10.0, 2.0) == pytest.approx(10.0 / (2 * math.pi))
    assert units.area_light_radiance(10.0, 2.0, normalize=False) == pytest.approx(10.0 / math.pi)
    np.testing.assert_allclose(units.light_tint((1, 0.5, 0.25), exposure=1.0), [2, 1, 0.5])
    np.testing.assert_allclose(units.light_tint((1, 1, 1), 0.0, (0.5, 0.25, 1.0)), [0.5, 0.25, 1.0])


def test_settings_mapping():
    assert order_for("HAAR") == 1 and order_for("M2") == 2 and order_for("M3") == 3
    assert threshold_for("CUSTOM", 0.123) == 0.123
    assert threshold_for("PRODUCTION", 0.5) < threshold_for("DEFAULT", 0.5) < threshold_for("PREVIEW", 0.5)
    s = BakeSettings(frame_start=3, frame_end=10, fps=25.0, order=3, threshold=0.01, threads=2)
    s.validate()
    assert s.frame_count == 8
    kw = s.solver_kwargs()
    assert kw["order"] == 3 and kw["threshold"] == 0.01 and kw["threads"] == 2 and kw["method"] == "space_time"
    assert kw["final_gather"] is False
    assert BakeSettings(frame_start=1, frame_end=2, fps=24.0, final_gather=True).solver_kwargs()["final_gather"]
    with pytest.raises(ValueError, match="no frame"):
        BakeSettings(frame_start=5, frame_end=4, fps=24.0).validate()


def test_layout_keeps_quads_and_triangulates_ngons():
    # Polygons: a quad (loops 0-3), a triangle (4-6), a pentagon (7-11).
    loop_vertices = np.array([0, 1, 2, 3, 1, 4, 2, 5, 6, 7, 8, 9])
    start, total = np.array([0, 4, 7]), np.array([4, 3, 5])
    tri_loops = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [7, 8, 9], [7, 9, 10], [7, 10, 11]])
    tri_polys = np.array([0, 0, 1, 2, 2, 2])
    lay = build_face_layout(loop_vertices, start, total, tri_loops, tri_polys)
    assert lay.face_sizes.tolist() == [4, 3, 3, 3, 3]
    assert lay.face_polygons.tolist() == [0, 1, 2, 2, 2]
    assert lay.corner_loops.tolist() == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 7, 9, 10, 7, 10, 11]
    np.testing.assert_array_equal(lay.face_indices, loop_vertices[lay.corner_loops])
    assert not lay.is_identity
    # A loop shared by several fan triangles gets the mean of their corners.
    vals = np.arange(len(lay.corner_loops), dtype=np.float32)[None, :, None].repeat(3, axis=2)
    loops = corner_to_loop_values(lay, vals)
    assert loops.shape == (1, 12, 3)
    assert loops[0, 7, 0] == pytest.approx((7 + 10 + 13) / 3)
    assert loops[0, 9, 0] == pytest.approx((9 + 11) / 2)
    assert loops[0, 3, 0] == 3


def test_face_areas():
    v = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], float)
    np.testing.assert_allclose(face_areas(v, np.array([4, 3]), np.array([0, 1, 2, 3, 0, 1, 2])), [2.0, 1.0])
