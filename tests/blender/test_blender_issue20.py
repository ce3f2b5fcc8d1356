"""Issue 20: inputs an ordinary user gives that used to bake silently wrong, or fail after the
whole solve.  Each case now gives the right answer, a warning naming the objects, or a clear
error before the solve that leaves the .blend as it was.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
import pytest
from blender_helpers import box_arrays, diffuse_material, mesh_object, read_radiance, snapshot

from space_time_radiosity import operators
from space_time_radiosity.core.scene import ExportError

pytestmark = pytest.mark.needs_sthr


def lamp(name: str = "Lamp", location=(0.0, 0.0, 0.5), energy: float = 200.0, kind: str = "POINT"):
    data = bpy.data.lights.new(name, kind)
    data.energy = energy
    data.shadow_soft_size = 0.0
    ob = bpy.data.objects.new(name, data)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


#: Quads per side of the room: one keeps a Default-quality bake under a second.
ROOM_DIVISIONS = 1


def room_scene(inward: bool, cube_scale=(1.0, 1.0, 1.0)):
    """A 4 × 4 × 3 m room (one mesh, closed, normals in or out), a point lamp under the ceiling
    and a 1 m cube standing in the middle, placed with ``cube_scale`` (the cube's mesh is
    symmetric, so a mirror leaves its world geometry where it was)."""
    scene = bpy.context.scene
    scene.frame_start = scene.frame_end = 1
    scene.sthr.quality = "DEFAULT"
    scene.world = None
    rv, rs, ri = box_arrays(1.0, ROOM_DIVISIONS, inward=inward)
    room = mesh_object("Room", rv, rs, ri)
    room.scale = (4.0, 4.0, 3.0)
    room.data.materials.append(diffuse_material("Wall", (0.6, 0.6, 0.6)))
    cv, cs, ci = box_arrays(1.0, 1, inward=False)
    cube = mesh_object("Cube", cv, cs, ci)
    cube.location = (0.0, 0.0, -1.0)
    cube.scale = cube_scale
    cube.data.materials.append(diffuse_material("CubeMat", (0.7, 0.7, 0.7)))
    lamp(location=(0.0, 0.0, 1.1))
    scene.frame_set(1)
    return room, cube


def face_means(ob: bpy.types.Object) -> np.ndarray:
    """Mean baked radiance (grey) of each polygon at frame 1."""
    r = read_radiance(ob, 1).mean(axis=1)
    me = ob.data
    return np.array([r[p.loop_start : p.loop_start + p.loop_total].mean() for p in me.polygons])


def face_centres(ob: bpy.types.Object) -> np.ndarray:
    mw = np.array(ob.matrix_world)
    return np.array([(mw @ np.array([*p.center, 1.0]))[:3] for p in ob.data.polygons])


def by_place(ob: bpy.types.Object) -> np.ndarray:
    """Face means ordered by the faces' world centres (so mirrored copies line up)."""
    c = np.round(face_centres(ob), 6)
    order = np.lexsort((c[:, 2], c[:, 1], c[:, 0]))
    return face_means(ob)[order]


THRESHOLD = 0.05  # Default quality: every radiance within ε of the radiance scale


# ------------------------------------------------------------------------------------------------
# Item 2: mirrored objects
# ------------------------------------------------------------------------------------------------


def test_mirrored_object_bakes_like_its_unmirrored_copy(empty_scene):
    """Scale (−1, 1, 1) baked the cube black (its faces turned inward by the reversed winding)."""
    room, cube = room_scene(inward=True)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    plain, plain_room = by_place(cube), face_means(room).mean()
    cube.scale = (-1.0, 1.0, 1.0)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    mirrored, mirrored_room = by_place(cube), face_means(room).mean()
    peak = plain.max()
    assert peak > 0.5
    np.testing.assert_allclose(mirrored, plain, atol=THRESHOLD * peak)
    assert abs(mirrored_room - plain_room) <= THRESHOLD * plain_room


def test_mirror_flipping_during_the_animation_is_refused_before_solving(empty_scene):
    room, cube = room_scene(inward=True)
    scene = bpy.context.scene
    scene.frame_end = 3
    for f, sx in ((1, 1.0), (2, -1.0)):  # constant keys: mirrored from frame 2 on
        cube.scale = (sx, 1.0, 1.0)
        cube.keyframe_insert("scale", frame=f)
    from bpy_extras import anim_utils

    ad = cube.animation_data
    for fc in anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves:
        for kp in fc.keyframe_points:
            kp.interpolation = "CONSTANT"
    scene.frame_set(1)
    before = snapshot()
    sthr = pytest.importorskip("sthr")
    with pytest.raises(sthr.InvalidSceneError, match="'Cube'.*frame 2.*mirrored"):
        operators._prepare(bpy.context)
    with pytest.raises(RuntimeError, match="'Cube'.*frame 2"):
        bpy.ops.sthr.bake()
    assert snapshot() == before


# ------------------------------------------------------------------------------------------------
# Item 3: which side receives
# ------------------------------------------------------------------------------------------------


def test_room_with_outward_normals_is_lit_inside(empty_scene):
    """The default cube scaled up, a lamp inside: black before (one-sided, normals out). With
    Surfaces = Automatic the closed room receives on its inside, exactly like the same room with
    its normals turned in; One-Sided keeps it black, as documented."""
    room, cube = room_scene(inward=True)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    inside = face_means(room)
    bpy.ops.sthr.clear_bake()
    bpy.data.objects.remove(room)
    room, _ = room_scene_outward_only()
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    outward = face_means(room)
    assert inside.max() > 0.5
    np.testing.assert_allclose(np.sort(outward), np.sort(inside), atol=THRESHOLD * inside.max())
    assert any("receives light on its inside" in w for w in operators.last_bake["warnings"])
    bpy.context.scene.sthr.surfaces = "ONE_SIDED"
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    assert face_means(room).max() == 0.0
    bpy.context.scene.sthr.surfaces = "TWO_SIDED"
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(np.sort(face_means(room)), np.sort(inside), atol=THRESHOLD * inside.max())


def room_scene_outward_only():
    """Only the room again, with outward normals (the cube and lamp stay)."""
    rv, rs, ri = box_arrays(1.0, ROOM_DIVISIONS, inward=False)
    room = mesh_object("Room", rv, rs, ri)
    room.scale = (4.0, 4.0, 3.0)
    room.data.materials.append(bpy.data.materials["Wall"])
    bpy.context.scene.frame_set(1)
    return room, None


def test_open_plane_lit_from_its_back(empty_scene):
    """A single plane lit from the side its normal points away from: Cycles renders the lit
    side; Automatic makes open meshes two-sided, so it receives."""
    scene = bpy.context.scene
    scene.frame_start = scene.frame_end = 1
    scene.world = None
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    plane = mesh_object("Plane", v, np.array([4], np.uint32), np.array([0, 3, 2, 1], np.uint32))  # faces −z
    plane.data.materials.append(diffuse_material("P", (0.5, 0.5, 0.5)))
    lamp(location=(0.0, 0.0, 1.0))
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    # E at the centre = I/r² with I = P/(4π); L = ρE/π (a corner sees cosθ/r² less).
    got = read_radiance(plane, 1).mean()
    centre = 0.5 * (200.0 / (4 * np.pi)) / np.pi
    assert 0.1 * centre < got <= centre * 1.01
    # The bake shows the lit back (the front gets nothing), and the report says so.
    assert any("object 'Plane' is lit only on the back" in w for w in operators.last_bake["warnings"])


def test_plane_lit_on_both_sides_bakes_its_front(empty_scene):
    """A panel lit on both sides (a lamp above its front, a brighter one under its back) bakes
    its front's light, as Cycles' bake does (it looks along the normal), not the sum of both:
    the same as the one-sided plane under the same lamps."""
    scene = bpy.context.scene
    scene.frame_start = scene.frame_end = 1
    scene.world = None
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    plane = mesh_object("Panel", v, np.array([4], np.uint32), np.array([0, 1, 2, 3], np.uint32))  # faces +z
    plane.data.materials.append(diffuse_material("P", (0.5, 0.5, 0.5)))
    lamp("Above", location=(0.0, 0.0, 1.0))
    lamp("Below", location=(0.0, 0.0, -1.0), energy=800.0)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    two = read_radiance(plane, 1)
    assert not any("lit only on the back" in w for w in operators.last_bake["warnings"])
    scene.sthr.surfaces = "ONE_SIDED"
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(two, read_radiance(plane, 1), rtol=1e-5)


# ------------------------------------------------------------------------------------------------
# Item 4: re-baking with the lightmap modes on
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["DISPLAY", "FINAL_GATHER"])
def test_rebake_in_a_lightmap_mode_reads_the_original_materials(empty_scene, tmp_path, mode):
    """Display made every surface a 1.0 emitter on re-bake, Final Gather lost the colours (a red
    wall turned grey), and the EXRs were overwritten with that."""
    room, cube = room_scene(inward=True)
    room.data.materials[0] = diffuse_material("RedWall", (0.7, 0.1, 0.1))
    bpy.context.scene.sthr.quality = "PREVIEW"
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "modes.blend"))
    props = bpy.context.scene.sthr
    props.bake_lightmaps = True
    props.texel_density = 4.0
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    first = {ob.name: read_radiance(ob, 1) for ob in (room, cube)}
    props.lightmap_mode = mode
    assert room.material_slots[0].material.name != "RedWall"  # the mode's override
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    for ob in (room, cube):
        np.testing.assert_allclose(read_radiance(ob, 1), first[ob.name], rtol=1e-6, atol=1e-7)
    r = first["Room"].mean(axis=0)
    assert r[0] > 3 * r[1]  # still red
    assert props.lightmap_mode == mode and room.material_slots[0].material.name != "RedWall"
    props.lightmap_mode = "ORIGINAL"
    assert room.material_slots[0].material.name == "RedWall"


# ------------------------------------------------------------------------------------------------
# Item 7: output conditions checked before the solve
# ------------------------------------------------------------------------------------------------


def _lightmap_scene(tmp_path, folder: str | None = None):
    room, cube = room_scene(inward=True)
    bpy.context.scene.sthr.quality = "PREVIEW"
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "out.blend"))
    props = bpy.context.scene.sthr
    props.bake_lightmaps = True
    props.texel_density = 4.0
    if folder is not None:
        props.bake_folder = folder
    return room, cube


def _refused_before_solving(match: str) -> None:
    """``_prepare`` (everything before the solve) raises; the operator reports it and the
    .blend is as it was."""
    before = snapshot()
    with pytest.raises(ExportError, match=match):
        operators._prepare(bpy.context)
    with pytest.raises(RuntimeError, match=match):  # bpy raises the operator's error report
        bpy.ops.sthr.bake()
    assert snapshot() == before


def test_negative_frames_with_lightmaps_are_refused_before_solving(empty_scene, tmp_path):
    _lightmap_scene(tmp_path)
    props = bpy.context.scene.sthr  # the scene's own range cannot start below 0; the bake's can
    props.use_scene_frame_range = False
    props.frame_start, props.frame_end = -2, 1
    _refused_before_solving("frame numbers ≥ 0")


def test_colliding_lightmap_names_are_refused_before_solving(empty_scene, tmp_path):
    room, cube = _lightmap_scene(tmp_path)
    cube.name = "A/B"
    other = cube.copy()
    other.data = cube.data.copy()
    other.name = "A_B"
    other.location.x += 1.5
    bpy.context.scene.collection.objects.link(other)
    bpy.context.scene.frame_set(1)
    _refused_before_solving("same lightmap files")


def test_bake_folder_that_is_a_file_is_refused_with_its_cause(empty_scene, tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file")
    _lightmap_scene(tmp_path, str(blocker / "maps"))
    _refused_before_solving("is a file, not a folder")
    assert blocker.read_text() == "a file"


def test_unwritable_bake_folder_is_refused_with_its_cause(empty_scene, tmp_path):
    if os.geteuid() == 0:
        folder = "/proc/sthr_bake_test"  # not even root can create folders there
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        folder = str(ro / "maps")
    _lightmap_scene(tmp_path, folder)
    before = snapshot()
    with pytest.raises(ExportError, match="cannot write to the lightmap bake folder|cannot be created") as info:
        operators._prepare(bpy.context)
    assert "None" not in str(info.value)
    assert snapshot() == before
    assert not os.path.exists(folder)


# ------------------------------------------------------------------------------------------------
# Item 9: one rule for relative output paths
# ------------------------------------------------------------------------------------------------


def test_relative_bake_folder_needs_a_saved_blend(empty_scene, tmp_path, monkeypatch):
    room_scene(inward=True)
    monkeypatch.chdir(tmp_path)
    props = bpy.context.scene.sthr
    props.bake_lightmaps = True
    props.bake_folder = "sthr_bake"  # plain relative, no //
    assert not bpy.data.filepath
    _refused_before_solving("save the .blend first")
    assert not (tmp_path / "sthr_bake").exists()
    # Saved: a plain relative folder is beside the .blend, like //.
    blend = tmp_path / "saved" / "scene.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    from space_time_radiosity.blender import lightmaps
    from space_time_radiosity.properties import lightmap_settings

    assert lightmaps.bake_folder(lightmap_settings(bpy.context.scene)) == str(blend.parent / "sthr_bake")


def test_usd_export_during_a_bake_follows_the_operator_rule(empty_scene, tmp_path, monkeypatch):
    room_scene(inward=True)
    monkeypatch.chdir(tmp_path)
    props = bpy.context.scene.sthr
    props.export_usd = True
    for path in ("//sthr_bake/scene.usdc", "scene.usdc"):
        props.usd_filepath = path
        _refused_before_solving("save the .blend first")
        with pytest.raises(RuntimeError, match="save the .blend first"):
            bpy.ops.sthr.export_usd(filepath=path)
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------------
# Item 10 and the solver's warnings, seen from Blender
# ------------------------------------------------------------------------------------------------


def test_collection_mode_without_a_collection_is_refused(empty_scene):
    room_scene(inward=True)
    bpy.context.scene.sthr.object_source = "COLLECTION"
    _refused_before_solving("no collection is chosen")


def test_point_light_scaled_flat_still_bakes(empty_scene):
    """A point light scaled to 0 along one axis was refused as "non-finite"."""
    room, cube = room_scene(inward=True)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    reference = face_means(cube)
    bpy.data.objects["Lamp"].scale = (1.0, 1.0, 0.0)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(face_means(cube), reference, rtol=1e-6)


def test_spot_light_scaled_flat_keeps_its_direction_or_is_named(empty_scene):
    room, cube = room_scene(inward=True)
    bpy.data.objects.remove(bpy.data.objects["Lamp"])
    spot = lamp("Spot", location=(0.0, 0.0, 1.1), kind="SPOT")  # points down (−Z)
    spot.scale = (1.0, 1.0, 0.0)
    bpy.context.scene.frame_set(1)
    # The cone's pool lies inside the cube's one-quad top: its face mean says whether the spot
    # still points down (at the corners, where the final gather reads, the pool is dark).
    bpy.context.scene.sthr.final_gather = False
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    assert face_means(cube)[np.argmax(face_centres(cube)[:, 2])] > 0.5  # the top is lit
    spot.scale = (0.0, 1.0, 0.0)
    bpy.context.scene.frame_set(1)
    _refused_before_solving("light 'Spot' is scaled to zero at frame 1")


def test_faceless_meshes_are_skipped_and_listed(empty_scene):
    room, cube = room_scene(inward=True)
    for name in ("Empty A", "Empty B"):
        me = bpy.data.meshes.new(name)
        me.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
        bpy.context.scene.collection.objects.link(bpy.data.objects.new(name, me))
    prepared = operators._prepare(bpy.context)
    listed = [w for w in prepared.exported.warnings if "without faces" in w]
    assert len(listed) == 1 and "'Empty A'" in listed[0] and "'Empty B'" in listed[0]
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    assert face_means(cube).max() > 0.5
    for ob in (room, cube):
        bpy.data.objects.remove(ob)
    bpy.data.objects.remove(bpy.data.objects["Lamp"])
    _refused_before_solving("no mesh object with faces.*'Empty A'.*'Empty B'")


def test_no_light_or_only_world_light_is_said(empty_scene):
    room, cube = room_scene(inward=True)
    bpy.data.objects.remove(bpy.data.objects["Lamp"])
    prepared = operators._prepare(bpy.context)
    assert any("nothing in the scene emits light" in w for w in prepared.exported.warnings)
    world = bpy.data.worlds.new("Sky")
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Strength"].default_value = 1.0
    bpy.context.scene.world = world
    prepared = operators._prepare(bpy.context)
    assert any("lit only by the world 'Sky'" in w for w in prepared.exported.warnings)


def test_duplicated_object_is_counted_once(empty_scene):
    """A second copy of the cube at the same place doubled its reflected light."""
    room, cube = room_scene(inward=True)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    reference = face_means(room).mean()
    copy = cube.copy()
    copy.data = cube.data.copy()
    copy.name = "Cube copy"
    bpy.context.scene.collection.objects.link(copy)
    prepared = operators._prepare(bpy.context)
    assert any("'Cube copy'" in w and "coincide" in w for w in prepared.exported.warnings), prepared.exported.warnings
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    assert abs(face_means(room).mean() - reference) <= THRESHOLD * reference
    np.testing.assert_array_equal(read_radiance(copy, 1), read_radiance(cube, 1))


def test_far_away_object_keeps_the_room_lit(empty_scene):
    """A 2 m plane 10⁶ m away made every other face "degenerate" (all black)."""
    room, cube = room_scene(inward=True)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    reference = face_means(room)
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(1e6, 0.0, 0.0))
    bpy.context.scene.frame_set(1)
    prepared = operators._prepare(bpy.context)
    assert not any("zero area" in w for w in prepared.exported.warnings)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    np.testing.assert_allclose(face_means(room), reference, atol=THRESHOLD * reference.max())


@pytest.mark.slow
def test_outward_room_and_mirrored_cube_match_cycles(empty_scene):
    """Against Cycles: the room with outward normals and a mirrored cube, baked by the add-on
    (Automatic), and a Cycles vertex bake (DIFFUSE direct + indirect + colour, 64 spp, 16
    bounces) of the same scene as Cycles renders it from inside — the room's normals turned in,
    the cube unmirrored (Cycles keeps a mirrored object's normals outward: measured, its bake is
    the same). Before, both baked black. Tolerance: the threshold ε (Default) plus Cycles' noise
    on a mean over ~100 vertices at 64 spp (≲ 1 %)."""
    global ROOM_DIVISIONS
    saved, ROOM_DIVISIONS = ROOM_DIVISIONS, 4
    try:
        room, cube = room_scene(inward=True)
    finally:
        ROOM_DIVISIONS = saved
    cv, cs, ci = box_arrays(1.0, 3, inward=False)
    mat = cube.data.materials[0]
    bpy.data.objects.remove(cube)
    cube = mesh_object("Cube", cv, cs, ci)
    cube.location = (0.0, 0.0, -1.0)
    cube.data.materials.append(mat)
    bpy.context.scene.frame_set(1)
    reference = cycles_vertex_bake([room, cube], spp=64)
    # The same scene as a user might have built it: outward room, mirrored cube.
    bpy.data.objects.remove(room)
    rv, rs, ri = box_arrays(1.0, 4, inward=False)
    room = mesh_object("Room", rv, rs, ri)
    room.scale = (4.0, 4.0, 3.0)
    room.data.materials.append(bpy.data.materials["Wall"])
    cube.scale = (-1.0, 1.0, 1.0)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    for ob in (room, cube):
        ours = per_vertex(ob, read_radiance(ob, 1)).mean()
        assert reference[ob.name] > 0.5
        assert abs(ours / reference[ob.name] - 1.0) <= THRESHOLD + 0.01, (ob.name, ours, reference[ob.name])


def per_vertex(ob: bpy.types.Object, corners: np.ndarray) -> np.ndarray:
    """Corner values averaged per vertex (what a POINT-domain Cycles bake gives)."""
    lv = np.empty(len(ob.data.loops), np.int64)
    ob.data.loops.foreach_get("vertex_index", lv)
    acc = np.zeros((len(ob.data.vertices), 3))
    np.add.at(acc, lv, corners)
    return acc / np.maximum(np.bincount(lv, minlength=len(ob.data.vertices)), 1)[:, None]


def cycles_vertex_bake(objs: list[bpy.types.Object], spp: int) -> dict[str, float]:
    """Mean per-vertex radiance of each object by Cycles' own vertex bake (as
    ../shared/tools/cycles_parity.py does it)."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device, c.samples, c.use_adaptive_sampling, c.seed = "CPU", spp, False, 0
    c.max_bounces = c.diffuse_bounces = 16
    c.glossy_bounces = c.transmission_bounces = 0
    for o in scene.objects:
        o.select_set(o in objs)
    for o in objs:
        o.data.color_attributes.new("cycles_ref", "FLOAT_COLOR", "POINT")
        o.data.color_attributes.active_color_name = "cycles_ref"
    bpy.context.view_layer.objects.active = objs[0]
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT", "COLOR"}, target="VERTEX_COLORS", margin=0)
    out = {}
    for o in objs:
        buf = np.empty(len(o.data.vertices) * 4, np.float32)
        o.data.attributes["cycles_ref"].data.foreach_get("color", buf)
        out[o.name] = float(buf.reshape(-1, 4)[:, :3].mean())
        o.data.color_attributes.remove(o.data.color_attributes["cycles_ref"])
    return out
