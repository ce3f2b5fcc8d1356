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
    assert kw["final_gather"] is True and kw["leaf_shapes"] is True
    off = BakeSettings(frame_start=1, frame_end=2, fps=24.0, final_gather=False).solver_kwargs()
    assert off["final_gather"] is False and off["leaf_shapes"] is False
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


# ------------------------------------------------------------------------------------------------
# Issue 20: surface sides and output paths (bpy-free)
# ------------------------------------------------------------------------------------------------


def _cube(inward: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [1, 3, 7, 5], [3, 2, 6, 7], [2, 0, 4, 6]]
    if inward:
        faces = [f[::-1] for f in faces]
    return v, np.full(6, 4, np.uint32), np.array(faces, np.uint32).ravel()


def test_closure_and_inside_test():
    from space_time_radiosity.core.sides import closure, points_inside

    v, s, i = _cube(inward=False)
    c = closure(v, s, i)
    assert c.closed and c.consistent and c.outward
    assert not closure(*_cube(inward=True)).outward
    # An open box (no top) is not closed; one face reversed is not consistent.
    assert not closure(v, s[:5], i[:20]).closed
    bad = i.copy()
    bad[:4] = bad[:4][::-1]
    assert closure(v, s, bad).closed and not closure(v, s, bad).consistent
    inside = points_inside(v, s, i, np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5], [0.3, 0.9, 0.1]]))
    assert inside.tolist() == [True, False, True]
    # The same cube with each face on its own four vertices (separate grids, as imported
    # meshes often are) is closed once coincident vertices are welded; moved 1e-3 apart, not.
    split_v = v[i]
    split_i = np.arange(len(i), dtype=np.uint32)
    c = closure(split_v, s, split_i)
    assert c.closed and c.consistent and c.outward
    apart = split_v.copy()
    apart[:4] += 1e-3
    assert not closure(apart, s, split_i).closed


def test_choose_sides_lights_the_side_the_lamps_are_on():
    from space_time_radiosity.core.scene import ExportedMesh
    from space_time_radiosity.core.sides import choose_sides

    def mesh(name, inward, world=np.eye(4), emission=0.0):
        v, s, i = _cube(inward)
        return ExportedMesh(
            name, v, s, i, np.full((6, 3), 0.5), np.full((6, 3), emission), world[None].copy()
        )

    big = np.diag([4.0, 4.0, 4.0, 1.0])
    big[:3, 3] = -1.5
    room_out, room_in, box = mesh("RoomOut", False, big), mesh("RoomIn", True, big), mesh("Box", False)
    plane = ExportedMesh("Plane", *_cube(False)[:1], np.array([4], np.uint32), np.array([0, 1, 3, 2], np.uint32),
                         np.full((1, 3), 0.5), np.zeros((1, 3)), np.eye(4)[None])
    lamp_inside_rooms_outside_box = np.array([[2.0, 2.0, 2.0]])
    notes = choose_sides([room_out, room_in, box, plane], lamp_inside_rooms_outside_box, "AUTO")
    assert (room_out.flip_normals, room_out.two_sided) == (True, False)  # the default cube room
    assert (room_in.flip_normals, room_in.two_sided) == (False, False)
    assert (box.flip_normals, box.two_sided) == (False, False)
    assert plane.two_sided and not plane.flip_normals  # open: both sides
    assert len(notes) == 1 and "'RoomOut'" in notes[0]
    # Lamps inside and a sun outside: both sides are lit.
    choose_sides([room_out], lamp_inside_rooms_outside_box, "AUTO", suns=True)
    assert room_out.two_sided and not room_out.flip_normals
    choose_sides([room_out, plane], lamp_inside_rooms_outside_box, "ONE_SIDED")
    assert not (room_out.two_sided or room_out.flip_normals or plane.two_sided)
    choose_sides([room_out, box], lamp_inside_rooms_outside_box, "TWO_SIDED")
    assert room_out.two_sided and box.two_sided
    glow = mesh("Glow", True, emission=1.0)
    choose_sides([glow], np.zeros((0, 3)), "ONE_SIDED")
    assert glow.two_sided  # Cycles emits mesh light from both sides


def test_output_paths_follow_one_rule(tmp_path):
    from space_time_radiosity.core.paths import check_writable_folder, resolve_output_path
    from space_time_radiosity.core.scene import ExportError

    blend = str(tmp_path / "shot" / "a.blend")
    assert resolve_output_path("//bake", blend, "bake folder") == str(tmp_path / "shot" / "bake")
    assert resolve_output_path("bake", blend, "bake folder") == str(tmp_path / "shot" / "bake")
    assert resolve_output_path(str(tmp_path / "abs"), "", "bake folder") == str(tmp_path / "abs")
    for rel in ("//bake", "bake", "sub/scene.usdc"):
        with pytest.raises(ExportError, match="save the .blend first"):
            resolve_output_path(rel, "", "bake folder")
    target = tmp_path / "new" / "deeper"
    check_writable_folder(str(target), "bake folder")
    assert not (tmp_path / "new").exists()  # created to try, removed again
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="is a file, not a folder"):
        check_writable_folder(str(tmp_path / "file" / "sub"), "bake folder")


def test_collection_choice_without_a_collection_is_an_error():
    with pytest.raises(ValueError, match="no collection is chosen"):
        BakeSettings(frame_start=1, frame_end=2, fps=24.0, collection="").validate()
    BakeSettings(frame_start=1, frame_end=2, fps=24.0, collection=None).validate()
