"""The Bake operator end to end: export → sthr solve → colour animation, and its failure modes.

Tests marked ``needs_sthr`` skip when the native module is not importable.
"""

from __future__ import annotations

import math
import threading

import bpy
import numpy as np
import pytest
from blender_helpers import (
    box_arrays,
    diffuse_material,
    keyframe_path,
    mesh_object,
    read_radiance,
    render_mean,
    snapshot,
)

from space_time_radiosity import operators
from space_time_radiosity.blender import bake_back, compat
from space_time_radiosity.properties import bake_settings

FRAMES = 5


def closed_box(rho: float, le: float) -> bpy.types.Object:
    v, sizes, idx = box_arrays(1.0, 2, inward=True)
    ob = mesh_object("Furnace", v, sizes, idx)
    ob.data.materials.append(diffuse_material("Furnace", (rho, rho, rho), emission=(1, 1, 1), strength=le))
    return ob


def moving_box_scene() -> dict[str, object]:
    """A room lit by its emissive ceiling, with a small box crossing it over FRAMES frames."""
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.sthr.quality = "PREVIEW"  # keeps the tests quick on two shared cores
    rv, rs, ri = box_arrays(2.0, 3, inward=True)
    room = mesh_object("Room", rv, rs, ri)
    room.data.materials.append(diffuse_material("Wall", (0.6, 0.6, 0.6)))
    room.data.materials.append(diffuse_material("Ceiling", (0.6, 0.6, 0.6), emission=(1, 1, 1), strength=2.0))
    starts = (np.cumsum(rs) - rs).astype(int)
    ceiling = np.array([np.allclose(rv[ri[s : s + 4], 2], 1.0) for s in starts])
    room.data.polygons.foreach_set("material_index", ceiling.astype(np.int32))
    bv, bs, bi = box_arrays(0.5, 1, inward=False)
    box = mesh_object("Box", bv, bs, bi)
    box.data.materials.append(diffuse_material("Box", (0.7, 0.7, 0.7)))
    path = np.zeros((FRAMES, 3), np.float32)
    path[:, 0] = np.linspace(-0.6, 0.6, FRAMES)
    path[:, 2] = -0.6
    keyframe_path(box, range(1, FRAMES + 1), path)
    scene.frame_set(1)
    return {"room": (room, rv, rs, ri, ceiling), "box": (box, bv, bs, bi, path)}


def direct_solution(sthr, data: dict[str, object]):
    """The same scene built straight through the Python API (no exporter)."""
    scene = sthr.Scene(frame_start=1, frame_count=FRAMES, fps=24.0)
    f32 = np.float32
    bbox, bv, bs, bi, path = data["box"]
    world = np.tile(np.eye(4), (FRAMES, 1, 1))
    world[:, :3, 3] = path
    i_box = scene.add_object(
        "Box", bv.astype(np.float64), bs, bi, np.full((len(bs), 3), f32(0.7), np.float64), np.zeros((len(bs), 3)), world
    )
    room, rv, rs, ri, ceiling = data["room"]
    emission = np.where(ceiling[:, None], 2.0, 0.0) * np.ones((1, 3))
    i_room = scene.add_object(
        "Room",
        rv.astype(np.float64),
        rs,
        ri,
        np.full((len(rs), 3), f32(0.6), np.float64),
        emission,
        np.tile(np.eye(4), (FRAMES, 1, 1)),
        # Closed and lit from inside: one-sided on its (inward) normals' side (core.sides; a
        # closed mesh is never two-sided under Surfaces = Automatic, its inside would be a furnace).
        two_sided=False,
    )
    settings = sthr.Settings(**bake_settings(bpy.context.scene).solver_kwargs())
    return sthr.solve(scene, settings), {"Box": i_box, "Room": i_room}


def _skip_if_stub(stats: dict) -> None:
    """Skip checks that need light transport while the bindings wrap the stub solver."""
    if dict(stats).get("method") == "stub":
        pytest.skip("the sthr module is the stub solver (no light transport yet)")


# ------------------------------------------------------------------------------------------------
# Needs the solver
# ------------------------------------------------------------------------------------------------


@pytest.mark.needs_sthr
def test_closed_box_bakes_to_le_over_one_minus_rho(empty_scene, sthr):
    rho, le = 0.5, 1.5
    empty_scene.frame_start, empty_scene.frame_end = 1, 3
    ob = closed_box(rho, le)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    expected = le / (1.0 - rho)
    # 1e-3: the solver's own tolerance for the furnace; float32 storage adds ~1e-7 relative.
    tol = 1e-3 + 4 * np.finfo(np.float32).eps
    for frame in (1, 2, 3):
        got = read_radiance(ob, frame)
        np.testing.assert_allclose(got, expected, rtol=tol)


@pytest.mark.needs_sthr
def test_moving_box_matches_the_python_api(empty_scene, sthr, tmp_path):
    data = moving_box_scene()
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    solution, index = direct_solution(sthr, data)
    box = data["box"][0]
    room = data["room"][0]
    baked = {
        name: np.stack([read_radiance(ob, f) for f in range(1, FRAMES + 1)])
        for name, ob in (("Box", box), ("Room", room))
    }
    for name, arr in baked.items():
        np.testing.assert_allclose(arr, solution.corner_radiance(index[name]), rtol=1e-5, atol=1e-6)
    floor = baked["Room"]
    # Save and reload keep the animation.
    path = str(tmp_path / "moving.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    room = bpy.data.objects["Room"]
    for f in (1, FRAMES):
        np.testing.assert_array_equal(read_radiance(room, f), floor[f - 1])
    # The colours change across frames: the box's shadow moves over the floor.
    _skip_if_stub(solution.stats)
    change = np.abs(floor[-1] - floor[0]) / np.maximum(floor[0], 1e-6)
    assert change.max() > 0.1, f"largest relative change between the first and last frame: {change.max():.3f}"


def _floor_mean(room: bpy.types.Object, frame: int) -> tuple[float, float]:
    """Area-weighted mean (and range) of the baked radiance over the floor strip z = −1, x ≥ 1/3."""
    values = read_radiance(room, frame).mean(axis=1)
    me = room.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    me.calc_loop_triangles()
    tri = np.empty(len(me.loop_triangles) * 3, np.int32)
    me.loop_triangles.foreach_get("loops", tri)
    tri = tri.reshape(-1, 3)
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    lv = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", lv)
    p = co[lv[tri]]  # (T, 3, 3)
    on_floor = np.all(np.isclose(p[:, :, 2], -1.0), axis=1) & np.all(p[:, :, 0] >= 1.0 / 3.0 - 1e-6, axis=1)
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)[on_floor]
    tri_mean = values[tri[on_floor]].mean(axis=1)
    v = values[tri[on_floor]]
    return float((area * tri_mean).sum() / area.sum()), float(v.max() - v.min())


@pytest.mark.needs_sthr
@pytest.mark.slow
def test_cycles_render_follows_the_solution(empty_scene, sthr, tmp_path):
    data = moving_box_scene()
    scene = empty_scene
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    scene.sthr.display_radiosity = True
    # An orthographic camera under the floor looking up frames exactly the strip of floor faces
    # x ∈ [1/3, 1], y ∈ [−1, 1] (the box's shadow reaches it at the last frame, not the first):
    # it sees the floor's back face, which the emission shader shows like the front.
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.0  # the larger image side: y
    cam.location = (2.0 / 3.0, 0.0, -1.5)
    cam.rotation_euler = (math.pi, 0.0, 0.0)
    scene.camera = cam
    world = bpy.data.worlds.new("Black")
    world.color = (0, 0, 0)
    compat.node_tree(world).nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world = world
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y = 12, 36
    r.resolution_percentage = 100
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.image_settings.color_mode = "RGB"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    c = scene.cycles
    c.device = "CPU"
    spp = 16
    c.samples = spp
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.max_bounces = 0
    means = {f: render_mean(str(tmp_path / f"f{f}.exr"), f) for f in (1, FRAMES)}
    expect = {f: _floor_mean(data["room"][0], f) for f in (1, FRAMES)}
    # Emission-only shading has no path-tracing noise: the only randomness is where each of the
    # spp samples falls inside its pixel (box filter = the pixel footprint), so each frame's image
    # mean is an unbiased estimate of the floor's area mean with standard deviation at most
    # range / √(12 · spp · pixels) (a uniform sample of a linear ramp over the whole range).
    # Allow four of those per frame, plus float32 rounding.
    npix = r.resolution_x * r.resolution_y
    sigma = {f: expect[f][1] / math.sqrt(12 * spp * npix) for f in (1, FRAMES)}
    for f in (1, FRAMES):
        assert means[f] == pytest.approx(expect[f][0], abs=4 * sigma[f] + 1e-5 * max(expect[f][0], 1e-3))
    _skip_if_stub(operators.last_bake["solver_stats"])
    ratio = means[FRAMES] / means[1]
    expected_ratio = expect[FRAMES][0] / expect[1][0]
    tol = sum(4 * sigma[f] / expect[f][0] for f in (1, FRAMES)) + 1e-4
    print(f"render means {means}, solution floor means {expect}, ratio {ratio:.5f} vs {expected_ratio:.5f} ± {tol:.5f}")
    assert ratio == pytest.approx(expected_ratio, rel=tol)
    assert abs(expected_ratio - 1.0) > 3 * tol, "the two frames should differ visibly"


@pytest.mark.needs_sthr
def test_rebake_replaces_and_clear_removes_everything(empty_scene, sthr):
    moving_box_scene()
    before = snapshot()
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    empty_scene.sthr.quality = "CUSTOM"
    empty_scene.sthr.threshold = 0.4
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    room = bpy.data.objects["Room"]
    assert [m.name for m in room.modifiers] == [bake_back.MODIFIER_NAME]
    assert len([o for o in bpy.data.objects if o.get(bake_back.TAG)]) == 2
    assert operators.last_bake["objects"] == 2
    empty_scene.sthr.display_radiosity = True
    assert bpy.ops.sthr.clear_bake() == {"FINISHED"}
    empty_scene.sthr.display_radiosity = False
    empty_scene.sthr.quality = "PREVIEW"
    empty_scene.frame_set(1)
    assert snapshot() == before


@pytest.mark.needs_sthr
def test_solver_error_names_the_object_and_changes_nothing(empty_scene, sthr):
    moving_box_scene()
    # A sheared transform: a rotated child of a non-uniformly scaled parent.
    parent = bpy.data.objects.new("Squash", None)
    empty_scene.collection.objects.link(parent)
    parent.scale = (1.0, 3.0, 1.0)
    box = bpy.data.objects["Box"]
    box.parent = parent
    box.rotation_euler = (0.0, 0.0, math.radians(30))
    empty_scene.frame_set(1)
    before = snapshot()
    with pytest.raises(RuntimeError, match="Box"):
        bpy.ops.sthr.bake()
    assert snapshot() == before


@pytest.mark.needs_sthr
def test_cancel_changes_nothing(empty_scene, sthr):
    moving_box_scene()
    before = snapshot()
    operators.request_cancel()
    assert bpy.ops.sthr.bake() == {"CANCELLED"}
    assert snapshot() == before
    # Cancelling from another thread while the solve runs.
    empty_scene.sthr.quality = "PRODUCTION"
    timer = threading.Timer(0.05, operators.request_cancel)
    timer.start()
    try:
        assert bpy.ops.sthr.bake() == {"CANCELLED"}
    finally:
        timer.cancel()
    empty_scene.sthr.quality = "PREVIEW"
    assert snapshot() == before


# ------------------------------------------------------------------------------------------------
# Rejected before the solve (no solver needed)
# ------------------------------------------------------------------------------------------------


def test_zero_area_mesh_reports_and_changes_nothing(empty_scene):
    moving_box_scene()
    v, sizes, idx = box_arrays(1.0, 1, inward=False)
    flat = mesh_object("Flat", np.zeros_like(v), sizes, idx)
    assert flat.name == "Flat"
    before = snapshot()
    with pytest.raises(RuntimeError, match="'Flat' has zero area"):
        bpy.ops.sthr.bake()
    assert snapshot() == before


def test_non_finite_transform_reports_and_changes_nothing(empty_scene):
    moving_box_scene()
    box = bpy.data.objects["Box"]
    box.animation_data_clear()
    box.location = (float("nan"), 0.0, 0.0)
    empty_scene.frame_set(1)
    before = snapshot()
    with pytest.raises(RuntimeError, match="'Box' has a non-finite transform"):
        bpy.ops.sthr.bake()
    # NaN != NaN: compare the matrices separately.
    after = snapshot()
    key = "object:Box:matrix"
    assert np.array_equal(np.array(after.pop(key)), np.array(before.pop(key)), equal_nan=True)
    assert after == before


@pytest.mark.needs_sthr
@pytest.mark.parametrize("kind", ["POINT", "SPOT", "SUN", "AREA"])
def test_light_units_end_to_end(empty_scene, sthr, kind):
    """A small grey patch 2 m under a light bakes to ρ·E/π with Blender's light units (notes §4.1)."""
    rho, d, half = 0.5, 2.0, 0.02
    empty_scene.frame_start = empty_scene.frame_end = 1
    v = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], np.float32)
    patch = mesh_object("Patch", v, np.array([4], np.uint32), np.arange(4, dtype=np.uint32))
    patch.data.materials.append(diffuse_material("Grey", (rho, rho, rho)))
    data = bpy.data.lights.new("Light", kind)
    data.energy = {"POINT": 100.0, "SPOT": 100.0, "SUN": 3.0, "AREA": 2.0}[kind]
    if kind in {"POINT", "SPOT"}:
        data.shadow_soft_size = 0.0
    if kind == "SPOT":
        data.spot_size = math.radians(30.0)
    if kind == "AREA":
        data.size = 0.1  # small against d: the patch sees it as a point of intensity Lₑ·A
    light = bpy.data.objects.new("Light", data)
    empty_scene.collection.objects.link(light)
    light.location = (0.0, 0.0, d)  # every light points along its local −Z: straight down
    empty_scene.frame_set(1)
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    if kind in {"POINT", "SPOT"}:
        irradiance = data.energy / (4 * math.pi) / d**2
    elif kind == "SUN":
        irradiance = data.energy
    else:
        # Lₑ = P/(π·A); a small source of area A at distance d gives E ≈ Lₑ·A/d².
        irradiance = data.energy / (math.pi * data.size**2) * data.size**2 / d**2
    # Over the patch cos θ / r² varies by < 0.02% (half-width 2 cm at 2 m); the small-source
    # approximation for the area light is good to (size/d)² ≈ 0.3%; allow 1%.
    np.testing.assert_allclose(read_radiance(patch, 1), rho * irradiance / math.pi, rtol=1e-2)
