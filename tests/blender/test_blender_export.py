"""Export of Blender data to the solver's arrays (no solver needed)."""

from __future__ import annotations

import math

import bpy
import numpy as np
import pytest
from blender_helpers import box_arrays, diffuse_material, keyframe_path, mesh_object, snapshot

from space_time_radiosity.blender import compat, export
from space_time_radiosity.properties import bake_settings


def _export():
    return export.export_scene(bpy.context, bake_settings(bpy.context.scene))


def test_mesh_arrays_object_space_and_motion(empty_scene):
    scene = empty_scene
    scene.frame_start, scene.frame_end = 3, 6
    scene.frame_set(5)
    v, sizes, idx = box_arrays(1.0, 2, inward=False)
    ob = mesh_object("Box", v, sizes, idx)
    ob.scale = (2.0, 2.0, 2.0)
    path = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0], [3, 1, 1]], np.float32)
    keyframe_path(ob, range(3, 7), path)
    scene.frame_set(5)
    before = snapshot()
    ex = _export()
    assert snapshot() == before, "export must not change the scene (current frame included)"
    (m,) = ex.meshes
    assert ex.frame_start == 3 and ex.frame_count == 4
    np.testing.assert_array_equal(m.vertices, v)  # object space: no scale, no motion applied
    np.testing.assert_array_equal(m.face_sizes, sizes)
    np.testing.assert_array_equal(m.face_indices, idx)
    assert m.layout.is_identity
    assert m.world_from_object.shape == (4, 4, 4)
    np.testing.assert_allclose(m.world_from_object[:, :3, 3], path)  # row-major: translation in the last column
    np.testing.assert_allclose(m.world_from_object[:, 0, 0], 2.0)
    np.testing.assert_allclose(m.world_from_object[:, 3], [[0, 0, 0, 1]] * 4)


def test_ngons_are_triangulated_and_mapped_to_loops(empty_scene):
    me = bpy.data.meshes.new("Mixed")
    # A hexagon, a quad and a triangle.
    hexagon = [(math.cos(a), math.sin(a), 0.0) for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]
    verts = hexagon + [(3, 0, 0), (4, 0, 0), (4, 1, 0), (3, 1, 0), (5, 0, 0), (6, 0, 0), (5, 1, 0)]
    me.from_pydata(verts, [], [list(range(6)), [6, 7, 8, 9], [10, 11, 12]])
    ob = bpy.data.objects.new("Mixed", me)
    bpy.context.scene.collection.objects.link(ob)
    (m,) = _export().meshes
    assert sorted(m.face_sizes.tolist()) == [3, 3, 3, 3, 3, 4]
    loop_vertices = np.array([lp.vertex_index for lp in me.loops])
    np.testing.assert_array_equal(m.face_indices, loop_vertices[m.layout.corner_loops])
    assert set(m.layout.corner_loops.tolist()) == set(range(len(me.loops)))


def test_materials_per_face(empty_scene):
    v, sizes, idx = box_arrays(1.0, 1, inward=False)
    ob = mesh_object("Box", v, sizes, idx)
    me = ob.data
    me.materials.append(diffuse_material("Red", (0.9, 0.1, 0.1)))
    me.materials.append(diffuse_material("Lamp", (0.2, 0.2, 0.2), emission=(1.0, 0.5, 0.25), strength=4.0))
    me.materials.append(diffuse_material("Blue", (0.1, 0.2, 1.5), principled=False))  # > 1: clamped
    emit = bpy.data.materials.new("Emit")
    nt = compat.node_tree(emit)
    nt.nodes.clear()
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (0.5, 1.0, 1.0, 1.0)
    e.inputs["Strength"].default_value = 2.0
    nt.links.new(e.outputs[0], nt.nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    me.materials.append(emit)
    me.polygons.foreach_set("material_index", np.array([0, 1, 2, 3, 0, 0], np.int32))
    (m,) = _export().meshes
    np.testing.assert_allclose(m.reflectance[0], [0.9, 0.1, 0.1], rtol=1e-6)
    np.testing.assert_allclose(m.reflectance[1], [0.2, 0.2, 0.2], rtol=1e-6)
    np.testing.assert_allclose(m.emission[1], [4.0, 2.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(m.reflectance[2], [0.1, 0.2, 0.999], rtol=1e-6)
    np.testing.assert_allclose(m.reflectance[3], [0, 0, 0])
    np.testing.assert_allclose(m.emission[3], [1.0, 2.0, 2.0], rtol=1e-6)
    np.testing.assert_allclose(m.emission[0], [0, 0, 0])


def _light(name: str, kind: str, **props) -> bpy.types.Object:
    data = bpy.data.lights.new(name, kind)
    for k, val in props.items():
        setattr(data, k, val)
    ob = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def test_lights_in_solver_units(empty_scene):
    v, sizes, idx = box_arrays(1.0, 1, inward=False)
    mesh_object("Box", v, sizes, idx)
    point = _light("Point", "POINT", energy=100.0, color=(1.0, 0.5, 0.25))
    point.location = (1, 2, 3)
    spot = _light("Spot", "SPOT", energy=50.0, spot_size=math.radians(40), spot_blend=0.3)
    spot.rotation_euler = (math.pi, 0, 0)  # points along +Z
    sun_data = _light("Sun", "SUN", energy=3.0).data
    has_exposure = hasattr(sun_data, "exposure")  # 4.5+; Blender 4.2's lights have no exposure
    if has_exposure:
        sun_data.exposure = 1.0
    area = _light("Area", "AREA", energy=20.0, shape="RECTANGLE", size=2.0, size_y=0.5)
    area.scale = (1.0, 2.0, 1.0)
    _light("Disk", "AREA", energy=10.0, shape="DISK", size=1.0)
    ex = _export()
    lights = {light.name: light for light in ex.lights}
    p = lights["Point"]
    np.testing.assert_allclose(p.intensity, 100.0 / (4 * math.pi))
    np.testing.assert_allclose(p.position[0], [1, 2, 3], atol=1e-6)
    np.testing.assert_allclose(p.color[0], [1.0, 0.5, 0.25])
    s = lights["Spot"]
    assert s.kind == "SPOT" and s.cone_angle == pytest.approx(math.radians(40)) and s.blend == pytest.approx(0.3)
    np.testing.assert_allclose(s.intensity, 50.0 / (4 * math.pi))
    np.testing.assert_allclose(s.direction[0], [0, 0, 1], atol=1e-6)
    sun = lights["Sun"]
    np.testing.assert_allclose(sun.intensity, 3.0)
    np.testing.assert_allclose(sun.color[0], [2.0, 2.0, 2.0] if has_exposure else [1.0, 1.0, 1.0])
    np.testing.assert_allclose(sun.direction[0], [0, 0, -1], atol=1e-6)
    emitters = {m.name: m for m in ex.meshes if m.is_light}
    a = emitters["Area"]
    np.testing.assert_allclose(a.emission[0], 20.0 / (math.pi * 2.0 * 0.5 * 2.0))  # scale included in A
    # Its world-space normal is −Z (Blender's emitting side): check the placed quad.
    w = a.world_from_object[0]
    q = (w[:3, :3] @ a.vertices[a.face_indices].T).T
    n = np.cross(q[2] - q[0], q[3] - q[1])
    assert n[2] < 0 and abs(n[0]) < 1e-9 and abs(n[1]) < 1e-9
    d = emitters["Disk"]
    np.testing.assert_allclose(d.emission[0], 10.0 / (math.pi * math.pi * 0.25))
    assert (d.face_sizes == 3).all()
    np.testing.assert_allclose(a.world_from_object[:, 1, 1], 2.0)
    # Cycles' area lights are not geometry: their emitters block no light; meshes do.
    assert not a.occludes and not d.occludes
    assert all(m.occludes for m in ex.meshes if not m.is_light)


def test_collection_filter_and_hidden_objects(empty_scene):
    v, sizes, idx = box_arrays(1.0, 1, inward=False)
    a = mesh_object("A", v, sizes, idx)
    b = mesh_object("B", v, sizes, idx)
    hidden = mesh_object("Hidden", v, sizes, idx)
    hidden.hide_render = True
    coll = bpy.data.collections.new("Only")
    empty_scene.collection.children.link(coll)
    coll.objects.link(b)
    assert sorted(m.name for m in _export().meshes) == ["A", "B"]
    props = empty_scene.sthr
    props.object_source = "COLLECTION"
    props.collection = coll
    assert [m.name for m in _export().meshes] == ["B"]
    assert a.name == "A"
