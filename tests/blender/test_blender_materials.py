"""Materials as Cycles renders them (issue 15, items 1, 2): the node walker, Cycles' DIFFUSE
COLOR / EMIT passes for what the walker cannot evaluate, and animated values per frame."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from blender_helpers import (
    add_shader_panel,
    diffuse_material,
    mesh_object,
    node_material,
    read_radiance,
    snapshot,
)

from space_time_radiosity.blender import compat, export
from space_time_radiosity.properties import bake_settings


def _export():
    return export.export_scene(bpy.context, bake_settings(bpy.context.scene))


def _plane(name: str, mat: bpy.types.Material, x: float = 0.0) -> bpy.types.Object:
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float) + [x, 0, 0]
    ob = mesh_object(name, v, np.array([4]), np.array([0, 1, 2, 3]))
    ob.data.materials.append(mat)
    return ob


def test_add_and_mix_shaders_are_followed(empty_scene):
    add, _ = add_shader_panel("Panel", 0.5, (1.0, 0.5, 0.25), 4.0)
    mix, nt, out = node_material("Mix")
    red = nt.nodes.new("ShaderNodeBsdfDiffuse")
    red.inputs["Color"].default_value = (0.8, 0.0, 0.0, 1.0)
    glow = nt.nodes.new("ShaderNodeEmission")
    glow.inputs["Strength"].default_value = 2.0
    m = nt.nodes.new("ShaderNodeMixShader")
    m.inputs[0].default_value = 0.25
    nt.links.new(red.outputs[0], m.inputs[1])
    nt.links.new(glow.outputs[0], m.inputs[2])
    reroute = nt.nodes.new("NodeReroute")
    nt.links.new(m.outputs[0], reroute.inputs[0])
    nt.links.new(reroute.outputs[0], out.inputs["Surface"])
    _plane("A", add)
    _plane("B", mix, x=2.0)
    scene = _export()
    a, b = scene.meshes
    np.testing.assert_allclose(a.reflectance[0], [0.5, 0.5, 0.5], rtol=1e-6)
    np.testing.assert_allclose(a.emission[0], [4.0, 2.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(b.reflectance[0], [0.6, 0.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(b.emission[0], [0.5, 0.5, 0.5], rtol=1e-6)
    assert not [w for w in scene.warnings if "material '" in w], scene.warnings


def test_principled_specular_layer_shows_cycles_diffuse_share(empty_scene):
    """At roughness 0 the dielectric layer of IOR n reflects F0 = ((n−1)/(n+1))² at every
    angle Cycles' albedo table sees, so the diffuse colour the bake shows is Base · (1 − F0);
    light leaves the surface with Base, as Cycles (reflective caustics off) shades a surface
    reached after a diffuse bounce without its specular layer."""
    mat = diffuse_material("Plastic", (0.8, 0.4, 0.2))
    p = mat.node_tree.nodes["Principled BSDF"]
    p.inputs["Specular IOR Level"].default_value = 0.5
    p.inputs["Roughness"].default_value = 0.0
    p.inputs["IOR"].default_value = 1.5
    _plane("P", mat)
    before = snapshot()
    (m,) = _export().meshes
    f0 = ((1.5 - 1.0) / (1.5 + 1.0)) ** 2
    np.testing.assert_allclose(m.shown_reflectance[0], np.array([0.8, 0.4, 0.2]) * (1.0 - f0), rtol=1e-4)
    np.testing.assert_allclose(m.reflectance[0], [0.8, 0.4, 0.2], rtol=1e-6)
    assert snapshot() == before
    assert [m.name for m in bpy.data.materials] == ["Plastic"]


def test_textured_principled_carries_light_with_its_texture(empty_scene):
    """A texture into a Principled BSDF with its specular layer and coat keyed: per face, the
    bake shows Cycles' diffuse colour under the layer and light leaves with the texture's colour;
    the user's material, its keys and the scene stay as they were."""
    ob = _textured_plane(empty_scene)
    mat = ob.data.materials[0]
    nt = mat.node_tree
    p = nt.nodes.new("ShaderNodeBsdfPrincipled")
    nt.links.new(nt.nodes["Image Texture"].outputs["Color"], p.inputs["Base Color"])
    nt.links.new(p.outputs["BSDF"], nt.nodes["Material Output"].inputs["Surface"])
    p.inputs["Roughness"].default_value = 0.0
    p.inputs["IOR"].default_value = 1.5
    level = p.inputs["Specular IOR Level"]
    for f, v in ((1, 0.5), (10, 0.25)):
        level.default_value = v
        level.keyframe_insert("default_value", frame=f)
    bpy.context.scene.frame_set(1)
    before = snapshot()
    (m,) = _export().meshes
    f0 = ((1.5 - 1.0) / (1.5 + 1.0)) ** 2
    texels = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.5]])
    np.testing.assert_allclose(m.reflectance, texels, atol=1e-4)
    np.testing.assert_allclose(m.shown_reflectance, texels * (1.0 - f0), atol=1e-4)
    assert snapshot() == before
    assert level.default_value == 0.5 and level.is_linked is False
    assert len(list(compat.action_fcurves(mat.node_tree.animation_data))) == 1
    assert [m.name for m in bpy.data.materials] == ["Textured"]


def _textured_plane(empty_scene) -> bpy.types.Object:
    """Two quads whose UVs sit inside the left (red) and right (blue) halves of a 4×1 image."""
    img = bpy.data.images.new("Halves", 4, 1, float_buffer=True)
    img.pixels.foreach_set(np.array([1, 0, 0, 1] * 2 + [0, 0, 1, 1] * 2, np.float32) * 0.5)
    mat, nt, out = node_material("Textured")
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = "Closest"
    tex.extension = "EXTEND"
    bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Color"])
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], float)
    ob = mesh_object("Tex", v, np.array([4, 4]), np.array([0, 1, 2, 3, 1, 4, 5, 2]))
    ob.data.materials.append(mat)
    uv = ob.data.uv_layers.new(name="UVMap")
    lo, hi = 0.05, 0.45
    coords = [(lo, 0.2), (hi, 0.2), (hi, 0.8), (lo, 0.8)] + [(lo + 0.5, 0.2), (hi + 0.5, 0.2), (hi + 0.5, 0.8), (lo + 0.5, 0.8)]
    uv.data.foreach_set("uv", np.array(coords, np.float32).ravel())
    return ob


def test_image_texture_per_face_through_cycles(empty_scene):
    ob = _textured_plane(empty_scene)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    engine = bpy.context.scene.render.engine
    before = snapshot()
    scene = _export()
    (m,) = scene.meshes
    np.testing.assert_allclose(m.reflectance, [[0.5, 0.0, 0.0], [0.0, 0.0, 0.5]], atol=1e-4)
    assert any("material 'Textured'" in w and "averaged over each face" in w for w in scene.warnings)
    # Nothing of the evaluation stays behind: objects, meshes, attributes, selection, engine.
    assert snapshot() == before
    assert ob.select_get() and bpy.context.view_layer.objects.active == ob
    assert bpy.context.scene.render.engine == engine


def test_colour_attribute_is_averaged_per_face(empty_scene):
    mat, nt, out = node_material("Painted")
    attr_node = nt.nodes.new("ShaderNodeVertexColor")
    attr_node.layer_name = "Paint"
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    nt.links.new(attr_node.outputs["Color"], bsdf.inputs["Base Color"])
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    ob = _plane("Painted", mat)
    paint = ob.data.color_attributes.new("Paint", "FLOAT_COLOR", "CORNER")
    corners = np.array([[0.1, 0.2, 0.3, 1], [0.3, 0.2, 0.1, 1], [0.5, 0.6, 0.7, 1], [0.7, 0.6, 0.5, 1]], np.float32)
    paint.data.foreach_set("color", corners.ravel())
    (m,) = _export().meshes
    # The vertex bake shades points just inside each corner: 1e-4 allows for that.
    np.testing.assert_allclose(m.reflectance[0], corners[:, :3].mean(axis=0), atol=1e-4)


def _key_linear(socket: bpy.types.NodeSocket, frames_values) -> None:
    for f, val in frames_values:
        socket.default_value = val
        socket.keyframe_insert("default_value", frame=f)
    nt = socket.id_data
    for fc in compat.action_fcurves(nt.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"


def test_keyframed_emission_strength_is_followed_per_frame(empty_scene):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 9
    mat, emission = add_shader_panel("Ramp", 0.5, (1.0, 0.5, 0.25), 1.0)
    _key_linear(emission.inputs["Strength"], [(1, 1.0), (9, 3.0)])
    scene.frame_set(1)
    _plane("Lamp", mat)
    out = _export()
    (m,) = out.meshes
    strength = 1.0 + 2.0 * np.arange(9) / 8.0
    per_frame = m.emission[0][None, :] * m.emission_scale[:, None]
    np.testing.assert_allclose(per_frame, strength[:, None] * [1.0, 0.5, 0.25], rtol=1e-6)
    assert scene.frame_current == 1
    assert not [w for w in out.warnings if "Ramp" in w], out.warnings


def test_keyframed_base_colour_and_hue_are_named(empty_scene):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 5
    mat = diffuse_material("Fading", (0.8, 0.8, 0.8), emission=(1, 0, 0), strength=1.0)
    p = mat.node_tree.nodes["Principled BSDF"]
    _key_linear(p.inputs["Base Color"], [(1, (0.8, 0.8, 0.8, 1.0)), (5, (0.2, 0.2, 0.2, 1.0))])
    _key_linear(p.inputs["Emission Color"], [(1, (1.0, 0.0, 0.0, 1.0)), (5, (0.0, 0.0, 1.0, 1.0))])
    scene.frame_set(1)
    _plane("Fading", mat)
    warnings = _export().warnings
    assert any("material 'Fading'" in w and "frames 2–5" in w and "frame 1" in w for w in warnings), warnings
    assert any("object 'Fading'" in w and "changes in colour" in w for w in warnings), warnings


def _sphere(segments: int, rings: int) -> bpy.types.Object:
    """A closed UV sphere of radius 1, normals out, in a fixed face order (bmesh's order
    changes between processes, and a clustered solve depends on it): the one of
    ``examples/bench/sphere_cap.py``."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "bench" / "sphere_cap.py"
    spec = importlib.util.spec_from_file_location("sphere_cap", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    verts, sizes, faces = module.uv_sphere(segments, rings)
    return mesh_object("Sphere", verts, sizes, np.concatenate(faces))


def _sphere_errors(quality: str, frames: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Bake a closed ρ = 0.5 sphere whose cap (area fraction f) is an Add-Shader emitter of
    strength keyed linearly 1 → 3, and return per frame the relative errors of the cap's and
    the rest's area-weighted mean radiance against the closed form.

    Inside a closed sphere every point sees every other with a form factor proportional to its
    area, so L_cap = E + ρ·f·E/(1 − ρ) = E(1 + f) and L_rest = f·E at every frame (the mean
    radiosity 2fE follows from energy balance alone, whatever the faceting)."""
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    scene.sthr.quality = quality
    ob = _sphere(48, 24)
    cap_mat, emission = add_shader_panel("Cap", 0.5, (1.0, 1.0, 1.0), 1.0)
    _key_linear(emission.inputs["Strength"], [(1, 1.0), (frames, 3.0)])
    ob.data.materials.append(diffuse_material("Wall", (0.5, 0.5, 0.5), principled=False))
    ob.data.materials.append(cap_mat)
    me = ob.data
    centres = np.array([p.center[:] for p in me.polygons])
    areas = np.array([p.area for p in me.polygons])
    cap = centres[:, 2] > 0.8
    me.polygons.foreach_set("material_index", cap.astype(np.int32))
    f = areas[cap].sum() / areas.sum()
    scene.frame_set(1)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    loop_total = np.array([p.loop_total for p in me.polygons])
    face_of_corner = np.repeat(np.arange(len(me.polygons)), loop_total)
    errors = np.zeros((frames, 2))
    for frame in range(1, frames + 1):
        e = 1.0 + 2.0 * (frame - 1) / (frames - 1)
        lum = read_radiance(ob, frame).mean(axis=1)
        face = np.bincount(face_of_corner, lum) / loop_total
        got_cap = (face * areas)[cap].sum() / areas[cap].sum()
        got_rest = (face * areas)[~cap].sum() / areas[~cap].sum()
        errors[frame - 1] = got_cap / (e * (1.0 + f)) - 1.0, got_rest / (f * e) - 1.0
    return errors[:, 0], errors[:, 1]


@pytest.mark.needs_sthr
@pytest.mark.slow
def test_keyframed_add_shader_emitter_is_followed_in_a_closed_sphere(empty_scene, sthr):
    """The cap's own radiance (its keyed emission plus the light it gets back) follows the
    ramp within 1 % at every frame at Production quality (ε = 0.01)."""
    cap, _rest = _sphere_errors("PRODUCTION")
    assert np.abs(cap).max() < 0.01, cap


@pytest.mark.needs_sthr
@pytest.mark.slow
def test_closed_sphere_meets_one_percent_at_default(empty_scene, sthr):
    """Issue 15's target: every frame within 1 % of the closed form, cap and rest, at Default."""
    cap, rest = _sphere_errors("DEFAULT")
    assert max(np.abs(cap).max(), np.abs(rest).max()) < 0.01, (cap, rest)


@pytest.mark.needs_sthr
def test_bake_report_lists_approximations_by_object(empty_scene, sthr):
    """The operator's info line names what was approximated; the panel's report groups it."""
    from space_time_radiosity.core import report

    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 2
    scene.sthr.quality = "PREVIEW"
    ob = _textured_plane(empty_scene)
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    scene.collection.objects.link(lamp)
    lamp.location = (1.0, 0.5, 2.0)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    groups = dict(report.from_json(scene.sthr.report))
    assert any("averaged over each face" in line for line in groups["Material 'Textured'"]), groups
    assert ob.name == "Tex"
    assert bpy.ops.sthr.clear_bake() == {"FINISHED"}
    assert scene.sthr.report == ""


def test_report_groups_by_first_subject():
    from space_time_radiosity.core import report

    lines = [
        "object 'A' deforms over frames 2–5",
        "material 'M': its diffuse colour changes",
        "object 'A': emission changes in colour",
        "the scene is lit only by nothing",
        "'Sheet' deforms over frames 3–5: baked rigid in its pose at frame 1",
        "sun 'Sun': its angle 5.73° is ignored",
    ]
    assert report.group(lines) == [
        ("Object 'A'", [lines[0], lines[2]]),
        ("Material 'M'", [lines[1]]),
        ("Scene", [lines[3]]),
        ("'Sheet'", [lines[4]]),
        ("Sun 'Sun'", [lines[5]]),
    ]
