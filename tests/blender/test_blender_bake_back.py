"""Writing results back (per-corner colour animation, display mode, clear), from fake arrays.

These tests need no solver: they export a scene, invent a radiance array with the solver's
shape (frames × corners × 3), and check what Blender plays back.
"""

from __future__ import annotations

import math

import bpy
import numpy as np
import pytest
from blender_helpers import box_arrays, diffuse_material, mesh_object, read_radiance, snapshot

from space_time_radiosity.blender import bake_back, compat, export
from space_time_radiosity.properties import bake_settings


def _scene(frames: int = 5):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 2, 1 + frames
    scene.frame_set(2)
    v, sizes, idx = box_arrays(1.0, 2, inward=False)
    ob = mesh_object("Box", v, sizes, idx)
    ob.data.materials.append(diffuse_material("Grey", (0.5, 0.5, 0.5)))
    return ob


def _fake(ex, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        m.name: rng.uniform(0.0, 3.0, (ex.frame_count, len(m.face_indices), 3)).astype(np.float32)
        for m in ex.meshes
        if not m.is_light
    }


def _export():
    return export.export_scene(bpy.context, bake_settings(bpy.context.scene))


def test_playback_per_frame_and_clamped(empty_scene):
    ob = _scene()
    ex = _export()
    rad = _fake(ex)
    bake_back.apply_solution(ex, rad)
    for k in range(ex.frame_count):
        np.testing.assert_array_equal(read_radiance(ob, 2 + k), rad["Box"][k])
    np.testing.assert_array_equal(read_radiance(ob, 0), rad["Box"][0])  # before the range: first frame
    np.testing.assert_array_equal(read_radiance(ob, 50), rad["Box"][-1])  # after it: last frame
    # The viewport shows it: the placeholder is the active and render colour attribute.
    colors = ob.data.color_attributes
    assert colors.active_color_name == bake_back.ATTR
    assert colors[colors.render_color_index].name == bake_back.ATTR


def test_ngon_loops_get_the_mean_of_their_corners(empty_scene):
    me = bpy.data.meshes.new("Hex")
    ring = [(math.cos(a), math.sin(a), 0.0) for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]
    me.from_pydata(ring, [], [list(range(6))])
    ob = bpy.data.objects.new("Hex", me)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.scene.frame_start = bpy.context.scene.frame_end = 1
    ex = _export()
    (m,) = ex.meshes
    rad = _fake(ex)
    bake_back.apply_solution(ex, rad)
    got = read_radiance(ob, 1)
    for loop in range(6):
        corners = np.flatnonzero(m.layout.corner_loops == loop)
        np.testing.assert_allclose(got[loop], rad["Hex"][0, corners].mean(axis=0), rtol=1e-6)


def test_rebake_replaces_and_clear_restores(empty_scene):
    ob = _scene()
    ob.data.color_attributes.new("Col", "BYTE_COLOR", "POINT")
    ob.data.color_attributes.active_color_name = "Col"
    before = snapshot()
    ex = _export()
    bake_back.apply_solution(ex, _fake(ex, 1))
    first_holders = {o.name for o in bpy.data.objects if o.get(bake_back.TAG)}
    rad2 = _fake(ex, 2)
    bake_back.apply_solution(_export(), rad2)
    assert [m.type for m in ob.modifiers] == ["NODES"]
    holders = [o for o in bpy.data.objects if o.get(bake_back.TAG)]
    assert len(holders) == 1 and len(first_holders) == 1
    np.testing.assert_array_equal(read_radiance(ob, 3), rad2["Box"][1])
    bpy.context.scene.frame_set(2)
    assert bake_back.clear_bake() == 1
    after = snapshot()
    assert after == before
    assert ob.data.color_attributes.active_color_name == "Col"


def test_display_mode_switches_materials_and_back(empty_scene):
    ob = _scene()
    ex = _export()
    bake_back.apply_solution(ex, _fake(ex))
    dg = bpy.context.evaluated_depsgraph_get()

    def evaluated_materials() -> set[str]:
        me = ob.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        idx = np.empty(len(me.polygons), np.int32)
        me.polygons.foreach_get("material_index", idx)
        return {me.materials[i].name for i in set(idx.tolist())}

    assert evaluated_materials() == {"Grey"}
    bpy.context.scene.sthr.display_radiosity = True
    dg.update()
    assert evaluated_materials() == {bake_back.DISPLAY_MATERIAL_NAME}
    assert [s.material.name for s in ob.material_slots] == ["Grey"]  # originals untouched
    # A re-export while in display mode still sees the original materials.
    (m,) = _export().meshes
    np.testing.assert_allclose(m.reflectance, 0.5, rtol=1e-6)
    bpy.context.scene.sthr.display_radiosity = False
    assert evaluated_materials() == {"Grey"}


def test_animation_survives_save_and_reload(empty_scene, tmp_path):
    ob = _scene()
    ex = _export()
    rad = _fake(ex)
    bake_back.apply_solution(ex, rad)
    path = str(tmp_path / "baked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(app_template="")
    bpy.ops.wm.open_mainfile(filepath=path)
    ob = bpy.data.objects["Box"]
    for k in (0, 3):
        np.testing.assert_array_equal(read_radiance(ob, 2 + k), rad["Box"][k])
    assert bake_back.has_bake()
    bake_back.clear_bake()
    assert not any(o.get(bake_back.TAG) for o in bpy.data.objects)
    assert not any(g.get(bake_back.TAG) for g in bpy.data.node_groups)


def _quad_with_two_frames(engine: str, tmp_path) -> dict[int, float]:
    """A camera-filling quad baked with two uniform colours; the rendered mean per frame."""
    from blender_helpers import render_mean

    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 2
    me = bpy.data.meshes.new("Quad")
    me.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [[0, 1, 2, 3]])
    ob = bpy.data.objects.new("Quad", me)
    scene.collection.objects.link(ob)
    ex = _export()
    rad = {"Quad": np.array([[[0.25, 0.5, 1.0]] * 4, [[3.0, 0.5, 0.25]] * 4], np.float32)}
    bake_back.apply_solution(ex, rad)
    scene.sthr.display_radiosity = True
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 1.0  # well inside the quad
    cam.location = (0, 0, 2)
    scene.camera = cam
    scene.world = None
    r = scene.render
    r.engine = engine
    r.resolution_x = r.resolution_y = 8
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    if engine == "CYCLES":
        scene.cycles.samples = 1
        scene.cycles.use_denoising = False
    return {f: render_mean(str(tmp_path / f"{engine}{f}.exr"), f) for f in (1, 2)}


def test_cycles_renders_the_display_mode(empty_scene, tmp_path):
    means = _quad_with_two_frames("CYCLES", tmp_path)
    # Uniform emission over the whole view: exact up to float32 (no noise to allow for).
    assert means[1] == pytest.approx((0.25 + 0.5 + 1.0) / 3, rel=1e-5)
    assert means[2] == pytest.approx((3.0 + 0.5 + 0.25) / 3, rel=1e-5)


@pytest.mark.slow
@pytest.mark.skipif(
    not __import__("os").environ.get("STHR_EEVEE_TESTS"),
    reason="set STHR_EEVEE_TESTS=1 (EEVEE compiles shaders in software here: about 1-2 minutes)",
)
def test_eevee_renders_the_display_mode(empty_scene, tmp_path):
    means = _quad_with_two_frames(compat.eevee_engine(), tmp_path)
    assert means[1] == pytest.approx((0.25 + 0.5 + 1.0) / 3, rel=1e-3)
    assert means[2] == pytest.approx((3.0 + 0.5 + 0.25) / 3, rel=1e-3)
