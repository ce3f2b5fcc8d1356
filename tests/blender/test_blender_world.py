"""The World's background baked as an environment light (issue 15, item 3): a uniform sky of
radiance Color × Strength, sampled per frame.

An unoccluded one-sided surface under a sky of radiance L has E = π·L exactly (every shadow ray
of the solver's estimate escapes), so it bakes to ρ·L with no sampling error; a closed room
gets nothing from it (every ray hits a wall); what remains is the solver's time resolution for
an animated strength.
"""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from blender_helpers import box_arrays, diffuse_material, mesh_object, read_radiance

from space_time_radiosity import operators
from space_time_radiosity.blender import compat

pytestmark = pytest.mark.needs_sthr

RHO = 0.5
COLOUR = (0.8, 0.6, 0.4)
#: f32 output and sums of quadrature weights: far below any sampling or refinement error.
RTOL = 1e-5


def world(name: str, colour=COLOUR, strength: float = 2.0) -> bpy.types.World:
    w = bpy.data.worlds.new(name)
    bg = compat.node_tree(w).nodes["Background"]
    bg.inputs["Color"].default_value = (*colour, 1.0)
    bg.inputs["Strength"].default_value = strength
    bpy.context.scene.world = w
    return w


def plane(frames: int = 1) -> bpy.types.Object:
    """A 2 m square facing +Z (ρ = 0.5), one-sided (Surfaces: One-sided)."""
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    scene.sthr.quality = "DEFAULT"
    scene.sthr.surfaces = "ONE_SIDED"
    verts = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64)
    ob = mesh_object("Plane", verts, np.array([4]), np.array([0, 1, 2, 3]))
    ob.data.materials.append(diffuse_material("Grey", (RHO,) * 3))
    return ob


def world_lights(prepared) -> list:
    return [lt for lt in prepared.exported.lights if lt.kind == "WORLD"]


def test_plane_under_the_world_bakes_to_rho_times_colour_times_strength(empty_scene):
    ob = plane()
    world("Sky", strength=2.0)
    prepared = operators._prepare(bpy.context)
    (sky,) = world_lights(prepared)
    np.testing.assert_allclose(sky.color, [COLOUR], rtol=1e-6)
    np.testing.assert_array_equal(sky.intensity, [2.0])
    assert not any("not baked" in w for w in prepared.exported.warnings), prepared.exported.warnings
    assert any("lit only by the world 'Sky'" in w for w in prepared.exported.warnings)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    want = RHO * np.array(COLOUR) * 2.0
    np.testing.assert_allclose(read_radiance(ob, 1), np.tile(want, (4, 1)), rtol=RTOL)

    # Automatic surfaces make the open plane two-sided: both sides see the sky, and the bake is
    # the front's, ρL, as Cycles bakes it (not the sum of both sides).
    bpy.context.scene.sthr.surfaces = "AUTO"
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(read_radiance(ob, 1), np.tile(want, (4, 1)), rtol=RTOL)


def test_world_without_nodes_uses_its_colour(empty_scene):
    """Before 5.0 a world with ``use_nodes`` off renders its flat colour (5.0 always uses the
    node tree, so there the Background node's values are taken, as in the test above)."""
    ob = plane()
    w = world("Flat", colour=(0.0, 0.0, 0.0), strength=0.0)
    prop = bpy.types.World.bl_rna.properties.get("use_nodes")
    if prop is None or getattr(prop, "is_deprecated", False):
        assert compat.world_uses_nodes(w)
        assert world_lights(operators._prepare(bpy.context)) == []  # black background
        pytest.skip("this Blender always renders the world's node tree")
    w.use_nodes = False
    w.color = (0.3, 0.2, 0.1)
    (sky,) = world_lights(operators._prepare(bpy.context))
    np.testing.assert_allclose(sky.color * sky.intensity[:, None], [[0.3, 0.2, 0.1]], rtol=1e-6)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(read_radiance(ob, 1), np.tile(RHO * np.array([0.3, 0.2, 0.1]), (4, 1)), rtol=RTOL)


def closed_room_with_lamp() -> bpy.types.Object:
    """A closed 4 × 4 × 3 m room (six quads, normals in, ρ = 0.6) with a point lamp inside."""
    scene = bpy.context.scene
    scene.frame_start = scene.frame_end = 1
    scene.sthr.quality = "PREVIEW"  # the comparison is exact at any quality
    rv, rs, ri = box_arrays(1.0, 1, inward=True)
    room = mesh_object("Room", rv, rs, ri)
    room.scale = (4.0, 4.0, 3.0)
    room.data.materials.append(diffuse_material("Wall", (0.6, 0.6, 0.6)))
    data = bpy.data.lights.new("Lamp", "POINT")
    data.energy = 200.0
    data.shadow_soft_size = 0.0
    lamp = bpy.data.objects.new("Lamp", data)
    lamp.location = (0.3, -0.2, 0.8)
    scene.collection.objects.link(lamp)
    return room


def test_closed_room_gets_nothing_from_a_bright_world(empty_scene):
    room = closed_room_with_lamp()
    bpy.context.scene.world = None
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    dark = read_radiance(room, 1)
    world("Bright", colour=(1.0, 1.0, 1.0), strength=50.0)
    # Everything inside the closed room: the world is not solved at all, and the note says why.
    prepared = operators._prepare(bpy.context)
    assert world_lights(prepared) == []
    assert any("world 'Bright' is not solved" in w and "'Room'" in w for w in prepared.exported.warnings)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(read_radiance(room, 1), dark, rtol=RTOL, atol=0.0)
    # A black plane outside the room (black, so that the ε scale, the brightest first bounce,
    # stays the room's): the world is solved, and still nothing enters.
    verts = np.array([[-1, -1, 10], [1, -1, 10], [1, 1, 10], [-1, 1, 10]], np.float64)
    outside = mesh_object("Outside", verts, np.array([4]), np.array([0, 1, 2, 3]))
    outside.data.materials.append(diffuse_material("Black", (0.0, 0.0, 0.0)))
    prepared = operators._prepare(bpy.context)
    assert len(world_lights(prepared)) == 1
    # The lamp inside keeps the room receiving on its inside only.
    room_mesh = next(m for m in prepared.exported.meshes if m.name == "Room")
    assert not room_mesh.two_sided and not room_mesh.flip_normals
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    lit = read_radiance(room, 1)
    assert dark.max() > 0.1
    np.testing.assert_allclose(lit, dark, rtol=RTOL, atol=0.0)


def test_animated_world_strength_is_followed(empty_scene):
    """Strength keyed 1 → 3 over frames 1–3 (linear): the export samples it per frame, and the
    bake follows it to the solver's time resolution (ε × the radiance scale)."""
    ob = plane(frames=3)
    w = world("Dawn", strength=1.0)
    strength = w.node_tree.nodes["Background"].inputs["Strength"]
    for frame, value in ((1, 1.0), (3, 3.0)):
        strength.default_value = value
        strength.keyframe_insert("default_value", frame=frame)
    for fc in compat.action_fcurves(w.node_tree.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    bpy.context.scene.frame_set(1)
    (sky,) = world_lights(operators._prepare(bpy.context))
    np.testing.assert_allclose(sky.intensity, [1.0, 2.0, 3.0], rtol=1e-6)
    assert bpy.context.scene.frame_current == 1
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    scale = RHO * np.array(COLOUR) * 2.0  # the time mean of the reflected radiance
    for frame, s in ((1, 1.0), (2, 2.0), (3, 3.0)):
        got = read_radiance(ob, frame)
        want = RHO * np.array(COLOUR) * s
        assert np.abs(got - want).max() <= 0.05 * scale.max(), (frame, got[0], want)
    assert read_radiance(ob, 3).mean() > 2.5 * read_radiance(ob, 1).mean()


def test_environment_texture_is_averaged(empty_scene):
    """An Environment Texture gives its image's mean linear colour × strength, and says so."""
    plane()
    w = world("HDRI", strength=1.5)
    nt = w.node_tree
    tex = nt.nodes.new("ShaderNodeTexEnvironment")
    # A byte image in sRGB: the top half 1.0, the bottom half 0.5 (encoded) in every channel.
    img = bpy.data.images.new("env", 8, 4, float_buffer=False)
    px = np.ones((4, 8, 4), np.float32)
    px[:2, :, :3] = 0.5  # rows 0–1 are the bottom (Blender's pixel order)
    img.pixels.foreach_set(px.ravel())
    tex.image = img
    nt.links.new(tex.outputs["Color"], nt.nodes["Background"].inputs["Color"])
    prepared = operators._prepare(bpy.context)
    (sky,) = world_lights(prepared)
    # Rows at latitudes ±67.5° and ±22.5°, weighted by cos(latitude); 0.5 in sRGB is 0.2140 linear.
    lin = ((0.5 + 0.055) / 1.055) ** 2.4
    lat = np.pi * ((np.arange(4) + 0.5) / 4 - 0.5)
    row = np.array([lin, lin, 1.0, 1.0])
    mean = (row * np.cos(lat)).sum() / np.cos(lat).sum()
    np.testing.assert_allclose(sky.color, np.full((1, 3), mean), rtol=1e-2)  # 8-bit pixels
    np.testing.assert_array_equal(sky.intensity, [1.5])
    assert any("'HDRI'" in m and "averaged" in m for m in prepared.exported.warnings), prepared.exported.warnings


def test_sky_texture_is_not_baked_and_said(empty_scene):
    plane()
    w = world("Sky Tex")
    nt = w.node_tree
    sky = nt.nodes.new("ShaderNodeTexSky")
    nt.links.new(sky.outputs["Color"], nt.nodes["Background"].inputs["Color"])
    prepared = operators._prepare(bpy.context)
    assert world_lights(prepared) == []
    assert any(
        "lit only by the world 'Sky Tex', which is not baked (a Sky Texture is not supported)" in m
        for m in prepared.exported.warnings
    ), prepared.exported.warnings
