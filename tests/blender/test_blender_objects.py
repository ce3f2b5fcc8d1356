"""Issue 15, items 4–6: nothing renderable is left out silently.

Curves, text, instances take part in the light transport (they shadow a plane) and are warned
about; geometry that cannot be represented is named; deforming meshes are reported with their
frames; light and ray-visibility details the solver does not follow are warned about.
"""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from blender_helpers import diffuse_material, read_radiance

from space_time_radiosity import operators
from space_time_radiosity.blender import bake_back, export
from space_time_radiosity.properties import bake_settings


def _export():
    return export.export_scene(bpy.context, bake_settings(bpy.context.scene))


def _warned(warnings: list[str], *parts: str) -> bool:
    return any(all(p in w for p in parts) for w in warnings)


def _lamp(name: str = "Lamp", kind: str = "POINT", location=(0.0, 0.0, 4.0), energy: float = 2000.0):
    data = bpy.data.lights.new(name, kind)
    data.energy = energy
    if kind in {"POINT", "SPOT"}:
        data.shadow_soft_size = 0.0
    if kind == "SUN":
        data.angle = 0.0
    ob = bpy.data.objects.new(name, data)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _ground(size=(8.0, 2.0), cuts=(32, 8)) -> bpy.types.Object:
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=cuts[0], y_subdivisions=cuts[1], size=1.0)
    ob = bpy.context.object
    ob.name = "Ground"
    ob.scale = (size[0], size[1], 1.0)
    ob.data.materials.append(diffuse_material("GroundMat", (0.7, 0.7, 0.7)))
    return ob


def _one_frame_scene() -> bpy.types.Scene:
    scene = bpy.context.scene
    scene.frame_start = scene.frame_end = 1
    scene.world = None
    scene.sthr.quality = "PREVIEW"
    return scene


def _cube_instance_collection() -> bpy.types.Collection:
    """A collection (not linked to the scene) holding one 0.8 m cube."""
    coll = bpy.data.collections.new("Source")
    bpy.ops.mesh.primitive_cube_add(size=0.8)
    cube = bpy.context.object
    cube.name = "SourceCube"
    for c in list(cube.users_collection):
        c.objects.unlink(cube)
    coll.objects.link(cube)
    return coll


def _under(ground: bpy.types.Object, x: float, half_width: float = 0.25) -> np.ndarray:
    """Loop mask of the ground corners whose vertex lies within ``half_width`` of world x, |y| < 0.3."""
    me = ground.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    world = np.asarray(ground.matrix_world)
    pos = co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]
    lv = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", lv)
    p = pos[lv]
    return (np.abs(p[:, 0] - x) < half_width) & (np.abs(p[:, 1]) < 0.3)


# ------------------------------------------------------------------------------------------------
# Item 4: every renderable object through the evaluated depsgraph
# ------------------------------------------------------------------------------------------------


@pytest.mark.needs_sthr
def test_curve_text_and_collection_instance_shadow_the_plane(empty_scene, sthr):
    """A bevelled curve, a text and a collection instance between a lamp and a plane darken the
    plane under them; they are warned about and the bake-back leaves them alone."""
    _one_frame_scene()
    ground = _ground()
    _lamp(location=(0.0, 0.0, 6.0))
    # A bevelled straight curve along y at x = −2.5, 1 m above the plane.
    curve_data = bpy.data.curves.new("Tube", "CURVE")
    curve_data.dimensions = "3D"
    curve_data.bevel_depth = 0.3
    spline = curve_data.splines.new("POLY")
    spline.points.add(1)
    spline.points[0].co = (-2.5, -0.8, 1.0, 1.0)
    spline.points[1].co = (-2.5, 0.8, 1.0, 1.0)
    tube = bpy.data.objects.new("Tube", curve_data)
    bpy.context.scene.collection.objects.link(tube)
    # An extruded text (a letter I: a bar along y, few faces) at x = 0, 1 m above the plane.
    text_data = bpy.data.curves.new("Sign", "FONT")
    text_data.body = "I"
    text_data.size = 3.0
    text_data.extrude = 0.05
    text_data.align_x, text_data.align_y = "CENTER", "CENTER"
    sign = bpy.data.objects.new("Sign", text_data)
    sign.location = (0.0, 0.0, 1.0)
    bpy.context.scene.collection.objects.link(sign)
    # A collection instance of a cube at x = 2.5.
    inst = bpy.data.objects.new("CubeInstance", None)
    inst.instance_type = "COLLECTION"
    inst.instance_collection = _cube_instance_collection()
    inst.location = (2.5, 0.0, 1.0)
    bpy.context.scene.collection.objects.link(inst)
    occluders = (tube, sign, inst)
    bpy.context.scene.frame_set(1)

    ex = _export()
    assert {m.name for m in ex.meshes if m.occluder_only} == {"Tube", "Sign", "CubeInstance/SourceCube[0]"}
    assert [m.name for m in ex.meshes if m.baked] == ["Ground"]
    assert _warned(ex.warnings, "curve 'Tube'", "text 'Sign'", "light and shadow the bake but cannot hold it")
    assert _warned(ex.warnings, "instance(s) of 'CubeInstance'", "Make Instances Real")

    assert bpy.ops.sthr.bake() == {"FINISHED"}
    assert _warned(operators.last_bake["warnings"], "'Tube'", "convert them to meshes")
    shadowed = read_radiance(ground, 1).mean(axis=1)
    for ob in occluders:  # the bake-back skipped them
        assert bake_back.RECORD not in ob and not ob.modifiers
    assert bake_back.RECORD not in bpy.data.objects["SourceCube"]
    for ob in occluders:
        ob.hide_render = True
    bpy.context.scene.frame_set(1)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    lit = read_radiance(ground, 1).mean(axis=1)
    for x, name in ((-3.0, "Tube"), (0.0, "Sign"), (3.0, "CubeInstance")):  # shadows: x · 6 / (6 − 1)
        under = _under(ground, x, 0.1)
        assert under.sum() >= 4
        ratio = shadowed[under].mean() / lit[under].mean()
        assert ratio < 0.6, f"under {name}: {ratio:.2f} of the unshadowed radiance"
    elsewhere = _under(ground, -1.5, 0.15)
    np.testing.assert_allclose(shadowed[elsewhere].mean(), lit[elsewhere].mean(), rtol=0.1)
    assert bpy.ops.sthr.clear_bake() == {"FINISHED"}


def _gn_points_instancer(count_from_frame: bool) -> bpy.types.Object:
    """A mesh object whose Geometry Nodes put a cube on each of ``frame`` points (or 2 points)."""
    me = bpy.data.meshes.new("Spawner")
    ob = bpy.data.objects.new("Spawner", me)
    bpy.context.scene.collection.objects.link(ob)
    ng = bpy.data.node_groups.new("Spawn", "GeometryNodeTree")
    ng.is_modifier = True
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = ng.nodes, ng.links
    out = nodes.new("NodeGroupOutput")
    points = nodes.new("GeometryNodeMeshLine")
    points.inputs["Offset"].default_value = (1.0, 0.0, 0.0)
    if count_from_frame:
        time = nodes.new("GeometryNodeInputSceneTime")
        to_int = nodes.new("FunctionNodeFloatToInt")
        links.new(time.outputs["Frame"], to_int.inputs[0])
        links.new(to_int.outputs[0], points.inputs["Count"])
    else:
        points.inputs["Count"].default_value = 2
    cube = nodes.new("GeometryNodeMeshCube")
    cube.inputs["Size"].default_value = (0.5, 0.5, 0.5)
    iop = nodes.new("GeometryNodeInstanceOnPoints")
    links.new(points.outputs[0], iop.inputs["Points"])
    links.new(cube.outputs[0], iop.inputs["Instance"])
    links.new(iop.outputs[0], out.inputs[0])
    ob.modifiers.new("Spawn", "NODES").node_group = ng
    return ob


def test_instance_set_changing_over_frames_warns(empty_scene):
    scene = empty_scene
    scene.frame_start, scene.frame_end = 1, 3
    _ground()
    _lamp()
    _gn_points_instancer(count_from_frame=True)
    scene.frame_set(1)
    ex = _export()
    kept = [m for m in ex.meshes if m.occluder_only]
    assert [m.name for m in kept] == ["Spawner/Spawner[0]"]  # the one cube present at frames 1–3
    assert kept[0].world_from_object.shape == (3, 4, 4)
    assert _warned(ex.warnings, "2 instance(s) are not present at every baked frame", "'Spawner' (appears at frame 2)")
    assert _warned(ex.warnings, "(appears at frame 3)")
    assert _warned(ex.warnings, "1 instance(s) of 'Spawner'", "Make Instances Real")
    assert not _warned(ex.warnings, "without faces")  # its own empty mesh is not reported


def test_geometry_nodes_instances_share_their_arrays(empty_scene):
    _ground()
    _lamp()
    _gn_points_instancer(count_from_frame=False)
    ex = _export()
    a, b = [m for m in ex.meshes if m.occluder_only]
    assert a.vertices is b.vertices and a.face_indices is b.face_indices  # one export per evaluated mesh
    np.testing.assert_allclose(b.world_from_object[0, :3, 3] - a.world_from_object[0, :3, 3], [1.0, 0.0, 0.0])


def test_unrepresentable_objects_are_named(empty_scene):
    _ground()
    _lamp()
    volume = bpy.data.objects.new("Smoke", bpy.data.volumes.new("Smoke"))
    bpy.context.scene.collection.objects.link(volume)
    hair = bpy.data.objects.new("Fur", bpy.data.hair_curves.new("Fur"))
    bpy.context.scene.collection.objects.link(hair)
    cloud = bpy.data.objects.new("Dust", bpy.data.pointclouds.new("Dust"))
    bpy.context.scene.collection.objects.link(cloud)
    ex = _export()
    assert _warned(ex.warnings, "hair curves 'Fur'", "point cloud 'Dust'", "volume 'Smoke'", "cannot be represented")


# ------------------------------------------------------------------------------------------------
# Item 5: deforming geometry
# ------------------------------------------------------------------------------------------------


def test_shape_key_animation_warns_with_its_frames(empty_scene):
    scene = empty_scene
    scene.frame_start, scene.frame_end = 1, 5
    _lamp()
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    sheet = bpy.context.object
    sheet.name = "Sheet"
    sheet.shape_key_add(name="Basis")
    lifted = sheet.shape_key_add(name="Lifted")
    co = np.empty(len(lifted.data) * 3, np.float32)
    lifted.data.foreach_get("co", co)
    co[2::3] += 0.5
    lifted.data.foreach_set("co", co)
    for frame, value in ((1, 0.0), (2, 0.0), (4, 1.0)):
        lifted.value = value
        lifted.keyframe_insert("value", frame=frame)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(3.0, 0.0, 0.0))
    smooth = bpy.context.object
    smooth.name = "Smooth"
    smooth.modifiers.new("Subdivision", "SUBSURF").levels = 2
    scene.frame_set(1)
    ex = _export()
    assert _warned(ex.warnings, "'Sheet' deforms over frames 3–5: baked rigid in its pose at frame 1")
    assert not _warned(ex.warnings, "'Smooth'")
    (sheet_mesh,) = [m for m in ex.meshes if m.name == "Sheet"]
    np.testing.assert_allclose(sheet_mesh.vertices[:, 2], 0.0)  # the pose of the current frame


def test_changing_vertex_count_warns(empty_scene):
    scene = empty_scene
    scene.frame_start, scene.frame_end = 1, 4
    _lamp()
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2.0)
    grows = bpy.context.object
    grows.name = "Grows"
    build = grows.modifiers.new("Build", "BUILD")
    build.frame_start, build.frame_duration = 1, 3
    scene.frame_set(4)
    ex = _export()
    assert _warned(ex.warnings, "'Grows' changes its vertex count over frames 1–3", "pose at frame 4")


# ------------------------------------------------------------------------------------------------
# Item 6: light details and ray visibility
# ------------------------------------------------------------------------------------------------


def test_light_details_are_warned(empty_scene):
    _ground()
    point = _lamp("Soft")
    point.data.shadow_soft_size = 0.25
    if hasattr(point.data, "use_soft_falloff"):
        point.data.use_soft_falloff = True
    spot = _lamp("Spot", "SPOT", location=(1.0, 0.0, 3.0))
    spot.data.shadow_soft_size = 0.1
    if hasattr(spot.data, "use_soft_falloff"):
        spot.data.use_soft_falloff = False
    sun = _lamp("Sun", "SUN")
    sun.data.angle = 0.1
    area = _lamp("Panel", "AREA", location=(0.0, 1.0, 3.0))
    area.data.spread = np.radians(90.0)
    hard = _lamp("NoShadow", location=(2.0, 0.0, 3.0))
    hard.data.use_shadow = False
    linked = _lamp("Linked", location=(-2.0, 0.0, 3.0))
    linked.light_linking.receiver_collection = bpy.data.collections.new("Receivers")
    ex = _export()
    w = ex.warnings
    # The radius is followed (soft shadows); Blender's soft falloff is not, and is named.
    if hasattr(point.data, "use_soft_falloff"):
        assert _warned(w, "light 'Soft'", "soft falloff is not followed", "radius 0.25 m")
    assert not _warned(w, "light 'Spot'", "radius")
    radii = {lt.name: lt.radius for lt in ex.lights}
    assert radii["Soft"] == pytest.approx(0.25) and radii["Spot"] == pytest.approx(0.1)
    assert _warned(w, "sun 'Sun'", "angle 5.73°")
    assert _warned(w, "area light 'Panel'", "spread 90°")
    assert _warned(w, "light 'NoShadow' casts no shadows")
    assert _warned(w, "light 'Linked'", "linking are ignored")
    assert not _warned(w, "'NoShadow'", "radius") and not _warned(w, "'Soft'", "linking")


def test_light_invisible_to_diffuse_rays_is_not_baked(empty_scene):
    _ground()
    _lamp("Seen")
    hidden = _lamp("Unseen", location=(1.0, 0.0, 3.0))
    hidden.visible_diffuse = False
    panel = _lamp("UnseenPanel", "AREA", location=(0.0, 1.0, 3.0))
    panel.visible_diffuse = False
    ex = _export()
    assert [lt.name for lt in ex.lights] == ["Seen"]
    assert not any(m.is_light for m in ex.meshes)
    assert _warned(ex.warnings, "light 'Unseen' is not baked", "Diffuse is off")
    assert _warned(ex.warnings, "light 'UnseenPanel' is not baked")


def test_object_ray_visibility_and_holdout_are_warned(empty_scene):
    ground = _ground()
    _lamp()
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, 0.0, 1.0))
    ghost = bpy.context.object
    ghost.name = "Ghost"
    ghost.visible_shadow = False
    ground.visible_diffuse = False
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(1.0, 0.0, 1.0))
    hole = bpy.context.object
    hole.name = "Hole"
    hole.is_holdout = True
    ex = _export()
    assert _warned(ex.warnings, "'Ghost'", "Shadow is off")
    assert _warned(ex.warnings, "'Ground'", "Diffuse is off", "still baked")
    assert _warned(ex.warnings, "'Hole'", "holdout")
    assert {m.name for m in ex.meshes if m.baked} == {"Ground", "Ghost", "Hole"}


def test_vertex_instancing_and_hidden_emitter_follow_the_render(empty_scene):
    """The child of a vertex instancer is drawn only at the vertices, and an instancer with
    Show Instancer for Render off is not drawn: both as in a render."""
    _ground()
    _lamp()
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.0, 1.0))
    dots = bpy.context.object
    dots.name = "Dots"
    dots.instance_type = "VERTS"
    dots.show_instancer_for_render = False
    bpy.ops.mesh.primitive_cube_add(size=0.2)
    dot = bpy.context.object
    dot.name = "Dot"
    dot.parent = dots
    ex = _export()
    assert {m.name for m in ex.meshes if m.baked} == {"Ground"}
    assert sorted(m.name for m in ex.meshes if m.occluder_only) == [f"Dots/Dot[{i}]" for i in range(4)]
    corners = sorted(tuple(np.round(m.world_from_object[0, :3, 3], 6)) for m in ex.meshes if m.occluder_only)
    assert corners == sorted((x, y, 1.0) for x in (-1.0, 1.0) for y in (-1.0, 1.0))
    assert _warned(ex.warnings, "'Dot', 'Dots': not rendered by Blender")
