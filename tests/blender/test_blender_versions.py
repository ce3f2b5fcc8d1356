"""What differs between Blender 4.2, 4.5 and 5.0 (``blender/compat.py``), and the file-system
rules that hold on every platform (Windows' reserved names, case-insensitive file systems,
paths across drives).

These run in whatever ``bpy`` runs them; ``scripts/test_blender_versions.sh`` runs them in each
version, so each branch of the compatibility module is taken in the version that needs it.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
import pytest
from blender_helpers import box_arrays, diffuse_material, keyframe_path, mesh_object, read_radiance, snapshot

from space_time_radiosity import operators
from space_time_radiosity.blender import bake_back, compat, lightmaps
from space_time_radiosity.core.lightmap import LightmapSettings
from space_time_radiosity.core.scene import ExportedMesh, ExportedScene, ExportError

FRAMES = 4


def _has_rna(struct: type, prop: str) -> bool:
    return prop in struct.bl_rna.properties


def _moving_scene() -> tuple[bpy.types.Object, bpy.types.Object]:
    """A room lit by an emissive ceiling and a box sliding over FRAMES frames."""
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES
    scene.sthr.quality = "PREVIEW"
    rv, rs, ri = box_arrays(2.0, 2, inward=True)
    room = mesh_object("Room", rv, rs, ri)
    room.data.materials.append(diffuse_material("Wall", (0.6, 0.6, 0.6), emission=(1, 1, 1), strength=1.0))
    bv, bs, bi = box_arrays(0.5, 1, inward=False)
    box = mesh_object("Box", bv, bs, bi)
    box.data.materials.append(diffuse_material("Box", (0.7, 0.7, 0.7)))
    path = np.zeros((FRAMES, 3), np.float32)
    path[:, 0] = np.linspace(-0.5, 0.5, FRAMES)
    keyframe_path(box, range(1, FRAMES + 1), path)
    scene.frame_set(1)
    return room, box


# ------------------------------------------------------------------------------------------------
# Version differences
# ------------------------------------------------------------------------------------------------


def test_path_properties_register_in_this_version(empty_scene):
    """The settings' path properties registered (4.2 refuses PATH_SUPPORTS_BLEND_RELATIVE)."""
    supported = _has_rna(bpy.types.StringProperty, "is_path_supports_blend_relative")
    assert compat.path_options() == ({"PATH_SUPPORTS_BLEND_RELATIVE"} if supported else set())
    for name in ("bake_folder", "usd_filepath"):
        prop = type(empty_scene.sthr).bl_rna.properties[name]
        assert prop.subtype in {"DIR_PATH", "FILE_PATH"}
        if supported:
            assert prop.is_path_supports_blend_relative
    assert empty_scene.sthr.bake_folder == "//sthr_bake"


def test_node_tree_of_new_materials_and_worlds(empty_scene):
    for idb in (bpy.data.materials.new("M"), bpy.data.worlds.new("W")):
        nt = compat.node_tree(idb)
        assert nt is not None and nt is idb.node_tree
        assert compat.node_tree(idb) is nt  # once it has one, nothing changes


def test_action_fcurves_read_keyframes_in_this_versions_layout(empty_scene):
    ob = mesh_object("K", *box_arrays(1.0, 1, inward=False))
    assert tuple(compat.action_fcurves(ob.animation_data)) == ()
    for f, x in ((1, 0.0), (5, 2.0)):
        ob.location.x = x
        ob.keyframe_insert("location", frame=f)
    curves = compat.action_fcurves(ob.animation_data)
    assert sorted((fc.data_path, fc.array_index) for fc in curves) == [("location", i) for i in range(3)]
    x = next(fc for fc in curves if fc.array_index == 0)
    assert [tuple(kp.co) for kp in x.keyframe_points] == [(1.0, 0.0), (5.0, 2.0)]
    if not hasattr(ob.animation_data.action, "fcurves"):  # 5.0: only layered Actions
        assert ob.animation_data.action_slot is not None


def test_light_settings_missing_in_older_versions_read_as_neutral(empty_scene):
    area = bpy.data.lights.new("A", "AREA")
    sun = bpy.data.lights.new("S", "SUN")
    assert compat.area_light_normalized(area) is (area.normalize if hasattr(area, "normalize") else True)
    assert compat.light_exposure(sun) == 0.0
    assert compat.light_temperature_color(sun) is None
    if hasattr(sun, "exposure"):
        sun.exposure = 1.5
        assert compat.light_exposure(sun) == 1.5
    if hasattr(sun, "use_temperature"):
        sun.use_temperature, sun.temperature = True, 3000.0
        rgb = compat.light_temperature_color(sun)
        assert rgb is not None and rgb[0] > rgb[2]  # warm


def test_eevee_engine_identifier_is_this_versions(empty_scene):
    engine = compat.eevee_engine()
    empty_scene.render.engine = engine
    assert empty_scene.render.engine == engine


@pytest.mark.needs_sthr
@pytest.mark.parametrize("integer_math", [True, False], ids=["integer-math", "float-math"])
def test_playback_indexing_in_both_node_group_variants(empty_scene, sthr, monkeypatch, integer_math):
    """Both playback groups show the solver's values at every frame: the Integer Math one
    (4.5, 5.0) and the float32 one Blender 4.2 gets (forced here where Integer Math exists)."""
    if integer_math and not compat.has_integer_math():
        pytest.skip("this Blender has no Integer Math node (4.2)")
    monkeypatch.setattr(compat, "has_integer_math", lambda: integer_math)
    room, box = _moving_scene()
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    ng = bpy.data.objects["Room"].modifiers[bake_back.MODIFIER_NAME].node_group
    kinds = {n.bl_idname for n in ng.nodes}
    assert ("FunctionNodeIntegerMath" in kinds) is integer_math
    assert bool(ng["exact_index"]) is integer_math
    solution, index = operators.last_solution["solution"], operators.last_solution["indices"]
    for name in ("Room", "Box"):
        played = np.stack([read_radiance(bpy.data.objects[name], f) for f in range(1, FRAMES + 1)])
        np.testing.assert_allclose(played, solution.corner_radiance(index[name]), rtol=1e-6, atol=1e-7)
    # Before the first frame and after the last, playback holds the end frames.
    np.testing.assert_array_equal(read_radiance(room, 0), read_radiance(room, 1))
    np.testing.assert_array_equal(read_radiance(room, FRAMES + 3), read_radiance(room, FRAMES))


@pytest.mark.needs_sthr
def test_a_group_of_the_other_variant_is_rebuilt(empty_scene, sthr, monkeypatch):
    if not compat.has_integer_math():
        pytest.skip("this Blender has no Integer Math node (4.2)")
    _moving_scene()
    monkeypatch.setattr(compat, "has_integer_math", lambda: False)  # as a 4.2 file would have it
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    monkeypatch.undo()
    assert bpy.ops.sthr.bake() == {"FINISHED"}  # re-baked where Integer Math exists
    group = bpy.data.objects["Room"].modifiers[bake_back.MODIFIER_NAME].node_group
    assert group["exact_index"]
    assert bpy.ops.sthr.bake() == {"FINISHED"}  # and the exact group is found again, not rebuilt
    assert bpy.data.objects["Room"].modifiers[bake_back.MODIFIER_NAME].node_group == group


@pytest.mark.needs_sthr
def test_float_playback_refuses_what_it_cannot_index(empty_scene, sthr, monkeypatch):
    """Without Integer Math, more than 2^24 values per object cannot be indexed exactly: the
    bake refuses before solving and changes nothing (limit lowered here to the test scene)."""
    room, _ = _moving_scene()
    monkeypatch.setattr(compat, "has_integer_math", lambda: False)
    loops = len(room.data.loops)
    monkeypatch.setattr(compat, "PLAYBACK_FLOAT_LIMIT", FRAMES * loops - 1)
    operators.last_solution.clear()
    before = snapshot()
    with pytest.raises(RuntimeError, match=f"'Room': {FRAMES} frames × {loops} corners exceeds"):
        bpy.ops.sthr.bake()
    assert snapshot() == before and not operators.last_solution  # refused before solving
    monkeypatch.setattr(compat, "PLAYBACK_FLOAT_LIMIT", FRAMES * loops)  # exactly at the limit: fine
    assert bpy.ops.sthr.bake() == {"FINISHED"}


def test_real_limit_is_two_to_the_24(empty_scene):
    assert compat.PLAYBACK_FLOAT_LIMIT == 2**24
    assert compat.playback_value_limit() == (None if compat.has_integer_math() else 2**24)
    # float32 holds every integer up to 2^24 and not 2^24 + 1: the limit is the exact one.
    assert float(np.float32(2**24 - 1)) == 2**24 - 1 and float(np.float32(2**24 + 1)) != 2**24 + 1


# ------------------------------------------------------------------------------------------------
# File names and paths that hold on every platform
# ------------------------------------------------------------------------------------------------


def _two_boxes(names: tuple[str, str]) -> None:
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 2
    scene.sthr.quality = "PREVIEW"
    for k, name in enumerate(names):
        ob = mesh_object(name, *box_arrays(1.0, 1, inward=False))
        ob.location.x = 3.0 * k
        ob.data.materials.append(diffuse_material(f"M{k}", (0.5, 0.5, 0.5), emission=(1, 1, 1), strength=1.0))


@pytest.mark.needs_sthr
@pytest.mark.parametrize(
    "names, message",
    [(("Box", "box"), "would write the same lightmap files"), (("Con", "Lamp"), "device name on Windows")],
    ids=["case-insensitive-clash", "windows-reserved"],
)
def test_lightmap_file_names_that_break_on_windows_or_macos_are_refused(empty_scene, sthr, tmp_path, names, message):
    _two_boxes(names)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "names.blend"))
    empty_scene.sthr.bake_lightmaps = True
    before = snapshot()
    with pytest.raises(RuntimeError, match=message):  # the operator's error report
        bpy.ops.sthr.bake()
    assert snapshot() == before
    assert not list(tmp_path.glob("**/*.exr")), "files were written"
    # The check itself names the problem.
    exported = ExportedScene(frame_start=1, frame_count=2, fps=24.0)
    tri = (np.zeros((3, 3)), np.array([3], np.uint32), np.arange(3, dtype=np.uint32))
    exported.meshes = [ExportedMesh(n, *tri, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((2, 4, 4))) for n in names]
    settings = LightmapSettings(folder=str(tmp_path / "lm"))
    with pytest.raises(ExportError, match=message):
        lightmaps.write_all(exported, None, {}, settings, {})


@pytest.mark.parametrize("name", ["con", "NUL", "Com1.001", "lpt9", "aux.x"])
def test_every_windows_device_name_is_caught(name):
    from space_time_radiosity.core.lightmap import safe_name

    assert safe_name(name).split(".")[0].upper() in lightmaps.WINDOWS_RESERVED


@pytest.mark.parametrize("name", ["Console", "Nullify", "COM", "LPT10x", "Box"])
def test_ordinary_names_are_not_device_names(name):
    assert name.split(".")[0].upper() not in lightmaps.WINDOWS_RESERVED


def test_blend_relative_paths_use_forward_slashes_and_survive_other_drives(empty_scene, tmp_path, monkeypatch):
    assert lightmaps._blend_relative(str(tmp_path / "x" / "a.exr")) == str(tmp_path / "x" / "a.exr")  # unsaved
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "f.blend"))
    rel = lightmaps._blend_relative(os.path.join(str(tmp_path), "sthr_bake", "a.0001.exr"))
    assert rel == "//sthr_bake/a.0001.exr"

    def other_drive(path: str, start: str | None = None) -> str:  # what Windows' relpath does
        raise ValueError("path is on mount 'D:', start on mount 'C:'")

    monkeypatch.setattr(bpy.path, "relpath", other_drive)
    far = str(tmp_path / "elsewhere" / "a.0001.exr")
    assert lightmaps._blend_relative(far) == far

