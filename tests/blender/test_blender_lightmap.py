"""EXR lightmap movies end to end: lightmap UVs, the EXR sequences against the solution, seams,
the Image Sequence wiring and material modes, and Cycles final gathering against path tracing.

Texel conventions (``sthr.lightmap``): texel (i, j) of a W×H map has its centre at UV
((i + ½)/W, (j + ½)/H); Blender's ``Image.pixels`` start at the bottom row (v = 0).
"""

from __future__ import annotations

import json
import os
import time

import bpy
import numpy as np
import pytest
from blender_helpers import box_arrays, diffuse_material, mesh_object

from space_time_radiosity import operators
from space_time_radiosity.blender import compat, lightmaps

pytestmark = pytest.mark.needs_sthr
lm = pytest.importorskip("sthr.lightmap")

#: Half-float rounding: 11 significant bits, relative error ≤ 2⁻¹¹ for normal numbers.
HALF_REL = 2.0**-11
FIRST = 3  # the bake starts at frame 3, so file numbers and image offsets are exercised
FRAMES = 3


def cornell_scene(divisions: int = 4, frames: int = FRAMES, first: int = FIRST, sphere: bool = False):
    """A closed 2 m room (red left wall, green right wall, white elsewhere, each side a d×d quad
    grid), a rotated white box, a ceiling area light whose power rises linearly 40 → 120 W over
    the frames, and a camera inside looking at the back wall."""
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = first, first + frames - 1
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.sthr.quality = "PREVIEW"
    rv, rs, ri = box_arrays(2.0, divisions, inward=True)
    room = mesh_object("Room", rv, rs, ri)
    for name, c in (("White", (0.73,) * 3), ("Red", (0.63, 0.065, 0.05)), ("Green", (0.14, 0.45, 0.091))):
        room.data.materials.append(diffuse_material(name, c, principled=False))
    starts = (np.cumsum(rs) - rs).astype(int)
    cx = np.array([rv[ri[s : s + 4], 0].mean() for s in starts])
    room.data.polygons.foreach_set(
        "material_index", np.where(np.isclose(cx, -1.0), 1, np.where(np.isclose(cx, 1.0), 2, 0)).astype(np.int32)
    )
    bv, bs, bi = box_arrays(0.7, 2, inward=False)
    box = mesh_object("Box", bv, bs, bi)
    box.data.materials.append(diffuse_material("BoxWhite", (0.73,) * 3, principled=False))
    box.location, box.rotation_euler = (0.3, 0.2, -0.65), (0.0, 0.0, 0.4)
    if sphere:
        bpy.ops.mesh.primitive_uv_sphere_add(segments=12, ring_count=6, radius=0.25, location=(-0.5, -0.2, -0.75))
        bpy.context.active_object.name = "Ball"
    light = bpy.data.lights.new("Lamp", "AREA")
    light.size = 0.6
    lamp = bpy.data.objects.new("Lamp", light)
    lamp.location = (0.0, 0.0, 0.97)
    scene.collection.objects.link(lamp)
    for f, p in ((first, 40.0), (first + frames - 1, 40.0 + 40.0 * (frames - 1))):
        light.energy = p
        light.keyframe_insert("energy", frame=f)
    for fc in compat.action_fcurves(light.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    cam = bpy.data.cameras.new("Cam")
    cam.lens = 16
    cam_ob = bpy.data.objects.new("Cam", cam)
    cam_ob.location, cam_ob.rotation_euler = (0.0, -0.98, 0.0), (np.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam_ob)
    scene.camera = cam_ob
    scene.frame_set(first)
    return room, box


def bake_with_lightmaps(tmp_path, density: float = 24.0) -> dict:
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "lightmaps.blend"))
    props = bpy.context.scene.sthr
    props.bake_lightmaps = True
    props.texel_density = density
    assert bpy.ops.sthr.bake() == {"FINISHED"}
    return dict(operators.last_solution)


def load_blender_image(path: str) -> np.ndarray:
    """(H, W, 3) float pixels read by Blender's own EXR loader, row 0 at the bottom (v = 0)."""
    img = bpy.data.images.load(path, check_existing=False)
    img.colorspace_settings.name = "Non-Color"
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[..., :3].astype(np.float64)


def face_uv_polygons(ob: bpy.types.Object, uv_map: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per polygon: UV corners (n, 2) of the lightmap UV map and object-space positions (n, 3)."""
    me = ob.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[uv_map].uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2).astype(np.float64)
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3).astype(np.float64)
    uvs, pos = [], []
    for p in me.polygons:
        loops = range(p.loop_start, p.loop_start + p.loop_total)
        uvs.append(uv[list(loops)])
        pos.append(co[[me.loops[i].vertex_index for i in loops]])
    return uvs, pos


def render_triangle(poly_uv: np.ndarray, p: np.ndarray) -> tuple[tuple[int, int, int], np.ndarray] | None:
    """The render triangle ((0,1,2) or (0,2,3)) of a face's UV polygon containing p, with the
    barycentric weights of p, or None."""
    tris = [(0, 1, 2)] if len(poly_uv) == 3 else [(0, 1, 2), (0, 2, 3)]
    for t in tris:
        a, b, c = poly_uv[list(t)]
        m = np.array([b - a, c - a]).T
        if abs(np.linalg.det(m)) < 1e-14:
            continue
        w1, w2 = np.linalg.solve(m, p - a)
        w = np.array([1 - w1 - w2, w1, w2])
        if (w >= -1e-9).all():
            return t, w
    return None


def face_params(pos: np.ndarray, tri: tuple[int, int, int], w: np.ndarray) -> tuple[float, float]:
    """Solver face parameters of the 3D point with weights w on render triangle ``tri``.

    Triangles: (w1, w2).  Quads here are planar parallelograms (grid squares), on which the
    solver's bilinear map is affine: X = Q0 + s(Q1 − Q0) + t(Q3 − Q0), solved by least squares.
    """
    x = (w[:, None] * pos[list(tri)]).sum(axis=0)
    if len(pos) == 3:
        return float(w[1]), float(w[2])
    m = np.array([pos[1] - pos[0], pos[3] - pos[0]]).T
    st, *_ = np.linalg.lstsq(m, x - pos[0], rcond=None)
    return float(st[0]), float(st[1])


def bilinear(img: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Bilinear sample (clamped edges) at UV p and the (column, row) of its four taps."""
    h, w = img.shape[:2]
    x, y = p[0] * w - 0.5, p[1] * h - 0.5
    fx, fy = int(np.floor(x)), int(np.floor(y))
    ax, ay = x - fx, y - fy
    taps, val = [], np.zeros(3)
    for di, dj, wt in ((0, 0, (1 - ax) * (1 - ay)), (1, 0, ax * (1 - ay)), (0, 1, (1 - ax) * ay), (1, 1, ax * ay)):
        i, j = min(max(fx + di, 0), w - 1), min(max(fy + dj, 0), h - 1)
        taps.append((i, j))
        val += wt * img[j, i]
    return val, taps


# ------------------------------------------------------------------------------------------------


def test_uv_map_is_created_without_touching_the_others(empty_scene, tmp_path):
    room, box = cornell_scene(frames=2)
    me = room.data
    me.uv_layers.new(name="Artist")
    me.uv_layers.new(name="Second")
    me.uv_layers.active = me.uv_layers["Second"]
    me.uv_layers["Artist"].active_render = True
    before = {lay.name: np.array([d.vector[:] for d in lay.uv]) for lay in me.uv_layers}
    box.data.uv_layers.new(name="sthr_lightmap")  # given: used as it is
    given = np.array([d.vector[:] for d in box.data.uv_layers["sthr_lightmap"].uv])
    sol = bake_with_lightmaps(tmp_path)
    assert sol
    assert [lay.name for lay in me.uv_layers] == ["Artist", "Second", "sthr_lightmap"]
    assert me.uv_layers.active.name == "Second"
    assert [lay.name for lay in me.uv_layers if lay.active_render] == ["Artist"]
    for name, uv in before.items():
        np.testing.assert_array_equal(np.array([d.vector[:] for d in me.uv_layers[name].uv]), uv)
    np.testing.assert_array_equal(np.array([d.vector[:] for d in box.data.uv_layers["sthr_lightmap"].uv]), given)
    # The packed map is inside [0, 1]² and gives every face area.
    uvs, _ = face_uv_polygons(room, "sthr_lightmap")
    allu = np.concatenate(uvs)
    assert allu.min() >= 0.0 and allu.max() <= 1.0
    assert min(0.5 * abs(np.cross(u[1] - u[0], u[2] - u[0])) for u in uvs) > 0.0
    # Clear Bake removes the map it created and only that one.
    assert bpy.ops.sthr.clear_bake() == {"FINISHED"}
    assert [lay.name for lay in me.uv_layers] == ["Artist", "Second"]
    assert "sthr_lightmap" in box.data.uv_layers
    assert me.uv_layers.active.name == "Second"


def test_exr_sequences_match_the_solution(empty_scene, tmp_path, sthr):
    """Files ``<object>.<frame:04>.exr`` beside the .blend, read back by Blender's own EXR
    loader, hold the solution at texel centres (within half-float rounding) and, at random
    points, a bilinear blend that lies within the solution's range over the taps' centres.

    Tolerances: a texel whose centre c lies in a face holds L(c) rounded to half, so
    |texel − L(c)| ≤ 2⁻¹¹·L(c).  Bilinear filtering at p returns Σ wₖ·texelₖ with wₖ ≥ 0,
    Σ wₖ = 1, so where all four tap centres cₖ lie in p's face,
    |bilinear(p) − L(p)| ≤ maxₖ |L(cₖ) − L(p)| + 2⁻¹¹·maxₖ L(cₖ).
    """
    room, box = cornell_scene()
    sol = bake_with_lightmaps(tmp_path)
    solution, index = sol["solution"], sol["indices"]
    folder = tmp_path / "sthr_bake"
    names = sorted(os.listdir(folder))
    assert names == [f"{o}.{f:04d}.exr" for o in ("Box", "Room") for f in range(FIRST, FIRST + FRAMES)]
    rng = np.random.default_rng(5)
    for ob in (room, box):
        uvs, pos = face_uv_polygons(ob, "sthr_lightmap")
        oi = index[ob.name]
        centre_checks = interp_checks = 0
        for k in range(FRAMES):
            frame = FIRST + k
            path = str(folder / f"{ob.name}.{frame:04d}.exr")
            img = load_blender_image(path)
            _, header = lm.read_lightmap(path)
            assert header["sthr:frame"] == str(frame)
            assert header["sthr:object"] == ob.name
            settings = json.loads(header["sthr:settings"])
            assert settings["order"] == 2 and settings["threshold"] == pytest.approx(0.2)
            assert json.loads(header["sthr:lightmap"])["texel_density"] == 24.0
            h, w = img.shape[:2]
            for f, (puv, ppos) in enumerate(zip(uvs, pos)):
                lo, hi = np.floor(puv.min(axis=0) * (w, h)).astype(int), np.ceil(puv.max(axis=0) * (w, h)).astype(int)
                # Texel centres inside the face.
                for j in range(max(lo[1], 0), min(hi[1], h)):
                    for i in range(max(lo[0], 0), min(hi[0], w)):
                        c = np.array([(i + 0.5) / w, (j + 0.5) / h])
                        hit = render_triangle(puv, c)
                        if hit is None:
                            continue
                        want = np.maximum(solution.radiance_at(oi, f, *face_params(ppos, *hit), k), 0.0)
                        np.testing.assert_allclose(img[j, i], want, rtol=HALF_REL, atol=1e-6)
                        centre_checks += 1
                # Random points whose four taps have their centres in this face.
                for _ in range(6):
                    t = (0, 1, 2) if len(puv) == 3 or rng.random() < 0.5 else (0, 2, 3)
                    a, b = rng.random(2)
                    a, b = (1 - a, 1 - b) if a + b > 1 else (a, b)
                    p = puv[t[0]] + a * (puv[t[1]] - puv[t[0]]) + b * (puv[t[2]] - puv[t[0]])
                    value, taps = bilinear(img, p)
                    centres = [np.array([(i + 0.5) / w, (j + 0.5) / h]) for i, j in taps]
                    hits = [render_triangle(puv, c) for c in centres]
                    if any(x is None for x in hits):
                        continue
                    lp = np.maximum(solution.radiance_at(oi, f, *face_params(ppos, *render_triangle(puv, p)), k), 0)
                    lc = np.array([np.maximum(solution.radiance_at(oi, f, *face_params(ppos, *x), k), 0) for x in hits])
                    tol = np.abs(lc - lp).max(axis=0) + HALF_REL * lc.max(axis=0) + 1e-6
                    assert (np.abs(value - lp) <= tol).all(), (ob.name, f, p, value, lp, tol)
                    interp_checks += 1
        print(f"{ob.name}: {centre_checks} texel centres and {interp_checks} bilinear points checked")
        assert centre_checks > 500 and interp_checks > 50


def test_bilinear_filtering_never_reads_an_empty_texel(empty_scene, tmp_path, sthr):
    """With Blender's lightmap-pack UVs (quads, and a UV sphere's triangles and quads), every
    texel that bilinear filtering reads from a point inside a face holds a value of that face
    (inside or footprint texel), at any point of any face."""
    cornell_scene(frames=1, first=1, sphere=True)
    sol = bake_with_lightmaps(tmp_path, density=16.0)
    solution, index = sol["solution"], sol["indices"]
    rng = np.random.default_rng(11)
    for name in ("Room", "Box", "Ball"):
        ob = bpy.data.objects[name]
        uvs, _ = face_uv_polygons(ob, "sthr_lightmap")
        corner = np.concatenate(uvs)  # every mesh here has no n-gons: corners = loops
        res = solution.lightmap_resolution(index[name], corner, 16.0, 16, 1024)
        _, kind = solution.rasterize_lightmap(index[name], corner, res, res, 0, margin=2)
        reached = 0
        for puv in uvs:
            tris = [(0, 1, 2)] if len(puv) == 3 else [(0, 1, 2), (0, 2, 3)]
            for t in tris:
                ab = rng.random((200, 2))
                flip = ab.sum(axis=1) > 1
                ab[flip] = 1 - ab[flip]
                pts = puv[t[0]] + ab[:, :1] * (puv[t[1]] - puv[t[0]]) + ab[:, 1:] * (puv[t[2]] - puv[t[0]])
                rows, cols, _w = lm.bilinear_taps(kind.shape, pts)
                k = kind[rows, cols]
                bad = ~np.isin(k, (lm.INSIDE, lm.FOOTPRINT))
                assert not bad.any(), f"{name}: bilinear taps of kinds {np.unique(k[bad])} at {pts[bad.any(axis=1)][:3]}"
                reached += k.size
        counts = np.bincount(kind.ravel(), minlength=4)
        print(f"{name}: {res}² map, texels empty/inside/footprint/gutter = {counts.tolist()}, {reached} taps checked")
        assert counts[lm.FOOTPRINT] > 0


def test_image_sequences_modes_and_restore(empty_scene, tmp_path):
    room, box = cornell_scene()
    cycles_before = {k: getattr(bpy.context.scene.cycles, k) for k in lightmaps.CYCLES_FINAL_GATHER}
    slots_before = [(s.link, s.material.name) for s in room.material_slots]
    bake_with_lightmaps(tmp_path)
    props = bpy.context.scene.sthr
    rec = room[lightmaps.RECORD].to_dict()
    img = bpy.data.images[rec["image"]]
    assert img.source == "SEQUENCE" and img.colorspace_settings.name == "Non-Color"
    assert img.filepath == f"//sthr_bake/Room.{FIRST:04d}.exr"  # relative to the .blend

    props.lightmap_mode = "DISPLAY"
    display = bpy.data.materials[rec["display"]]
    assert [(s.link, s.material) for s in room.material_slots] == [("OBJECT", display)] * 3
    props.lightmap_mode = "FINAL_GATHER"
    assert [s.link for s in room.material_slots] == ["OBJECT"] * 3
    for slot, (_, original) in zip(room.material_slots, slots_before):
        mat = slot.material
        assert mat.name != original and mat.cycles.emission_sampling == "NONE"
        nt = mat.node_tree
        mix = nt.nodes["STHR Final Gather"]
        assert mix.inputs["Fac"].links[0].from_socket.name == "Is Camera Ray"
        assert mix.inputs[1].links[0].from_node.name == "STHR Baked Radiance"  # other rays
        assert mix.inputs[2].links[0].from_node.bl_idname == "ShaderNodeBsdfDiffuse"  # camera rays
        assert nt.get_output_node("CYCLES").inputs["Surface"].links[0].from_node == mix
        tex = nt.nodes["STHR Lightmap"]
        assert tex.image == img and tex.extension == "EXTEND"
        iu = tex.image_user
        # Blender reads file (frame − frame_start + 1 + frame_offset) = frame.
        assert (iu.frame_start, iu.frame_offset, iu.frame_duration) == (FIRST, FIRST - 1, FRAMES)
        uvnode = tex.inputs["Vector"].links[0].from_node
        assert uvnode.bl_idname == "ShaderNodeUVMap" and uvnode.uv_map == "sthr_lightmap"
    cy = bpy.context.scene.cycles
    assert (cy.max_bounces, cy.diffuse_bounces, cy.caustics_reflective) == (1, 1, False)
    # The objects' own materials were never edited.
    for _, original in slots_before:
        assert not any(n.name.startswith("STHR") for n in bpy.data.materials[original].node_tree.nodes)

    props.lightmap_mode = "ORIGINAL"
    assert [(s.link, s.material.name) for s in room.material_slots] == slots_before
    assert {k: getattr(cy, k) for k in cycles_before} == cycles_before
    # Save and reload keep the wiring; Clear Bake removes it.
    props.lightmap_mode = "FINAL_GATHER"
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "lightmaps.blend"))
    room = bpy.data.objects["Room"]
    assert room.material_slots[0].material.node_tree.nodes["STHR Lightmap"].image.source == "SEQUENCE"
    assert bpy.ops.sthr.clear_bake() == {"FINISHED"}
    assert [(s.link, s.material.name) for s in room.material_slots] == slots_before
    assert not [m for m in bpy.data.materials if m.name.startswith("STHR")]
    assert not [i for i in bpy.data.images if i.name.startswith("STHR")]
    assert {k: getattr(bpy.context.scene.cycles, k) for k in cycles_before} == cycles_before


@pytest.mark.slow
def test_display_render_reads_each_frames_file(empty_scene, tmp_path):
    """Display mode, Cycles: scene frame FIRST + k shows file FIRST + k.  Emission only, a fixed
    seed and a static camera sample the same points at every frame, so the render of frame
    FIRST + k must equal, to float precision, the render of frame FIRST with the image user's
    offset moved on by k (which reads that file by construction), and differ from frame FIRST
    (the lamp power, hence every file, changes).  A frame outside the files would render
    Blender's missing-image magenta."""
    cornell_scene()
    bpy.data.objects["Lamp"].visible_camera = False  # only the baked emission is seen
    bake_with_lightmaps(tmp_path)
    scene = bpy.context.scene
    scene.sthr.lightmap_mode = "DISPLAY"
    scene.render.engine = "CYCLES"
    scene.cycles.device, scene.cycles.samples, scene.cycles.seed = "CPU", 4, 0
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = 24
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    users = [
        m.node_tree.nodes["STHR Lightmap"].image_user for m in bpy.data.materials if m.name.startswith("STHR Lightmap Display")
    ]
    assert len(users) == 2

    def render(name: str) -> np.ndarray:
        scene.render.filepath = str(tmp_path / f"{name}.exr")
        bpy.ops.render.render(write_still=True)
        px = load_blender_image(scene.render.filepath)
        magenta = (px[..., 0] > 0.9) & (px[..., 2] > 0.9) & (px[..., 1] < 0.1)
        assert not magenta.any(), f"{name} renders the missing-image colour"
        return px

    by_frame = []
    for k in range(FRAMES):
        scene.frame_set(FIRST + k)
        by_frame.append(render(f"frame{k}"))
    scene.frame_set(FIRST)
    for k in range(1, FRAMES):
        for iu in users:
            iu.frame_offset = FIRST - 1 + k
        forced = render(f"forced{k}")
        np.testing.assert_allclose(by_frame[k], forced, rtol=1e-6, atol=1e-7)
        change = abs(by_frame[k].mean() / by_frame[0].mean() - 1.0)
        assert change > 0.2, f"frame {FIRST + k} looks like frame {FIRST} (mean change {change:.3f})"
    print(f"display-mode render means by frame {[round(float(p.mean()), 5) for p in by_frame]}")


def _render(scene: bpy.types.Scene, path: str, spp: int) -> tuple[np.ndarray, float]:
    scene.cycles.samples = spp
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return load_blender_image(path), time.perf_counter() - t0


@pytest.mark.slow
def test_final_gather_matches_path_tracing(empty_scene, tmp_path):
    """Cornell-like room: final gathering from the baked lightmaps (64 spp, one bounce) against
    a 512 spp path-traced reference (16 bounces), 48×48 pixels, one frame.

    Where the error comes from: both renders compute direct light at the camera hit the same
    way (Cycles' next-event estimation), so the final-gather image differs from the reference
    only in the indirect part, which it reads from the baked radiance.  Its mean error is the
    indirect fraction f (measured from a direct-only render) times the relative error δ of the
    baked radiance the gather rays see, plus Monte-Carlo noise.  δ is the solver's
    discretisation error: it does not shrink with the threshold but does with the input mesh
    (measured on this room: δ ≈ 8 %, 5 %, 2.2 % for input faces of 1 m, 0.5 m and 0.25 m — 2, 4
    and 8 divisions per side — about first order in the face size; going from the PREVIEW to
    the PRODUCTION threshold changed it by < 1 %).  With 8 divisions we allow δ ≤ 5 % (about twice the measured value) and 4σ of the
    image means.  Pixel noise must be below plain path tracing at equal samples, and the
    render several times faster than the reference.
    """
    cornell_scene(divisions=8, frames=1, first=1)
    bake_with_lightmaps(tmp_path)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device, c.seed, c.use_adaptive_sampling, c.use_denoising = "CPU", 1, False, False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    scene.render.resolution_x = scene.render.resolution_y = 48
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"

    def path_tracing(bounces: int) -> None:
        c.max_bounces = c.diffuse_bounces = bounces
        c.glossy_bounces = c.transmission_bounces = c.volume_bounces = c.transparent_max_bounces = 0
        c.caustics_reflective = c.caustics_refractive = False

    path_tracing(16)
    ref, t_ref = _render(scene, str(tmp_path / "ref.exr"), 512)
    pt, t_pt = _render(scene, str(tmp_path / "pt.exr"), 64)
    path_tracing(0)
    direct, _ = _render(scene, str(tmp_path / "direct.exr"), 64)
    scene.sthr.lightmap_mode = "FINAL_GATHER"
    fg, t_fg = _render(scene, str(tmp_path / "fg.exr"), 64)

    m_ref, m_fg, m_dir = ref.mean(axis=(0, 1)), fg.mean(axis=(0, 1)), direct.mean(axis=(0, 1))
    indirect = 1.0 - m_dir / m_ref
    rel_rms = lambda a: float(np.sqrt(((a - ref) ** 2).mean()) / ref.mean())  # noqa: E731
    # Noise of an image mean: per-pixel noise of 64 spp path tracing over √pixels (upper bound
    # for the reference's and the final gather's, which are less noisy).
    sigma_mean = rel_rms(pt) / np.sqrt(ref.shape[0] * ref.shape[1])
    err = (m_fg - m_ref) / m_ref
    tol = indirect * 0.05 + 4 * sigma_mean
    print(
        f"\nreference 512 spp {t_ref:.2f} s, mean {np.round(m_ref, 4)}; indirect fraction {np.round(indirect, 3)}\n"
        f"final gather 64 spp {t_fg:.2f} s: mean error {np.round(100 * err, 2)} % (tolerance {np.round(100 * tol, 2)} %),"
        f" implied baked-radiance error δ {np.round(100 * err / indirect, 2)} %, pixel rel-RMS {rel_rms(fg):.4f}\n"
        f"path tracing 64 spp {t_pt:.2f} s: pixel rel-RMS {rel_rms(pt):.4f}; speed-up vs reference {t_ref / t_fg:.1f}×"
    )
    assert (np.abs(err) <= tol).all()
    assert rel_rms(fg) < rel_rms(pt)
    assert t_fg * 5 < t_ref
