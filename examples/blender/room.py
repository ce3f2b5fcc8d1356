#!/usr/bin/env python3
"""The lit room, built in Blender and baked headless with the Space-Time Radiosity add-on.

The Blender twin of the built-in Rust scene ``lit_room`` (``rust/sthr/src/scenes/rooms.rs``): a
closed 4 × 3 × 2.5 m room (x from 0 to 4, y from 0 to 3, floor at z = 0), its six surfaces
separate inward-facing grids of cells of about ``--cell`` metres (an odd count per side, as in
Rust); a red left wall (x = 0), a green right wall (x = 4), the rest light grey; a 0.6 m box
that slides 1.6 m along x and turns a quarter turn; a static 0.3 m square pillar from floor to
ceiling; a 0.5 m square area light of 40 W facing down 2 cm under the ceiling (radiance
40 / (π · 0.25), as Rust's emissive quad); a spot light on the left wall sweeping the back wall
(Rust intensity 80 W/sr, i.e. Blender power 80 · 4π W, cone 40°, blend 0.2); and a
0.6 × 0.4 m emissive panel (radiance (6, 5, 4)) 1 cm in front of the right wall.  24 frames at
24 fps by default.  One difference is Blender's, not ours: an emissive mesh emits from both of
its sides in Cycles (and so in the add-on), while Rust's panel emits from its front only; the
wall behind it is left out of the scores (``room_score.py``).

The script saves the scene, before baking, as ``OUT/room.blend`` (what ``room_reference.py``
bakes with Cycles), writes the geometry ``room_score.py`` needs as ``OUT/room_mesh.npz``, bakes
with the add-on (``bpy.ops.sthr.bake()``) and writes its played-back radiance, per frame and
vertex (each vertex the mean of its corners), as ``OUT/sthr.npy`` (frames × vertices × RGB,
float32, the mesh objects in name order) and the bake time in ``OUT/sthr.json``.

Usage::

    .venv/bin/python examples/blender/room.py --out DIR [--frames 24] [--cell 0.2]
        [--quality PREVIEW|DEFAULT|PRODUCTION] [--basis HAAR|M2|M3] [--threads T]
        [--no-final-gather]

Runs in bpy 4.2, 4.5 and 5.0; version differences go through the add-on's
``space_time_radiosity.blender.compat``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

ROOM_SIZE = (4.0, 3.0, 2.5)
LAMP_SIDE = 0.5
LAMP_HEIGHT = 2.48
LAMP_POWER = 40.0  # W; normalized area light: radiance P / (π · A) = 40 / (π · 0.25)
SPOT_INTENSITY = 80.0  # W/sr (Rust); Blender power = 4π · intensity
PANEL_EMISSION = (6.0, 5.0, 4.0)
#: Reflectances of floor, ceiling, front (y = 0), back (y = 3), left (x = 0), right (x = 4).
SURFACE_RHO = {
    "floor": (0.7, 0.7, 0.7),
    "ceiling": (0.75, 0.75, 0.75),
    "front": (0.7, 0.7, 0.7),
    "back": (0.7, 0.7, 0.7),
    "left": (0.65, 0.12, 0.1),
    "right": (0.14, 0.5, 0.12),
}
BOX_RHO = (0.6, 0.55, 0.45)
PILLAR_RHO = (0.6, 0.6, 0.6)

Vec3 = tuple[float, float, float]
Quad = tuple[Vec3, Vec3, Vec3, Vec3]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Build the lit room in Blender and bake it with the add-on")
    ap.add_argument("--out", type=Path, required=True, help="output directory (created)")
    ap.add_argument("--frames", type=int, default=24, help="number of frames at 24 fps (default 24)")
    ap.add_argument("--cell", type=float, default=0.2, help="cell size in metres (default 0.2, as lit_room)")
    ap.add_argument("--quality", default="DEFAULT", choices=["PREVIEW", "DEFAULT", "PRODUCTION"])
    ap.add_argument("--basis", default="M2", choices=["HAAR", "M2", "M3"])
    ap.add_argument("--threads", type=int, default=0, help="solver threads (0 = all cores)")
    ap.add_argument(
        "--final-gather",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="bake with the add-on's final gather (its default; --no-final-gather for the leaf values)",
    )
    ap.add_argument(
        "--artist-materials",
        action="store_true",
        help="Principled BSDFs with their default specular layer (evaluated by Cycles) and the "
        "panel's strength keyed 0.5x -> 1.5x over the shot (followed per frame): the materials "
        "an artist's scene has, to measure what reading them costs",
    )
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sthr-room-"))
    import bpy  # noqa: PLC0415  (after BLENDER_USER_RESOURCES)

    sys.path.insert(0, str(ROOT / "addon"))
    import space_time_radiosity  # noqa: PLC0415

    space_time_radiosity.register()
    try:
        return build_and_bake(bpy, args)
    finally:
        # bpy 4.2 crashes and 4.5 hangs when Python exits with the add-on still registered.
        space_time_radiosity.unregister()


def build_and_bake(bpy: Any, args: argparse.Namespace) -> int:
    from space_time_radiosity import operators  # noqa: PLC0415

    t0 = time.perf_counter()
    build_scene(bpy, args.frames, args.cell)
    if args.artist_materials:
        artist_materials(bpy, args.frames)
    t_build = time.perf_counter() - t0
    scene = bpy.context.scene
    objs = mesh_objects(scene)
    n_verts = sum(len(o.data.vertices) for o in objs)
    n_faces = sum(len(o.data.polygons) for o in objs)
    blend = args.out / "room.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=False)
    write_mesh_npz(args.out / "room_mesh.npz", objs, args.cell)
    print(
        f"room: {args.frames} frames at 24 fps, cells of {args.cell} m: {len(objs)} mesh objects, "
        f"{n_verts} vertices, {n_faces} faces (built in {t_build:.2f} s) → {blend}",
        flush=True,
    )

    props = scene.sthr
    props.quality = args.quality
    props.time_basis = args.basis
    props.threads = args.threads
    props.final_gather = args.final_gather
    t0 = time.perf_counter()
    result = bpy.ops.sthr.bake()
    t_bake = time.perf_counter() - t0
    if result != {"FINISHED"}:
        print(f"bake failed: {result}", file=sys.stderr)
        return 1
    lb = operators.last_bake
    print(
        f"sthr bake ({args.quality}, {args.basis}{', final gather' if args.final_gather else ''}): "
        f"{t_bake:.2f} s = export {lb['export_s']:.2f} s + solve {lb['solve_s']:.2f} s "
        f"+ bake-back {lb['bake_back_s']:.2f} s",
        flush=True,
    )
    t0 = time.perf_counter()
    frames = read_back(bpy, scene, objs)
    t_read = time.perf_counter() - t0
    np.save(args.out / "sthr.npy", frames)
    info = {
        "frames": args.frames,
        "cell": args.cell,
        "vertices": n_verts,
        "faces": n_faces,
        "quality": args.quality,
        "basis": args.basis,
        "final_gather": args.final_gather,
        "threads": args.threads,
        "bake_s": t_bake,
        "export_s": lb["export_s"],
        "solve_s": lb["solve_s"],
        "bake_back_s": lb["bake_back_s"],
        "read_back_s": t_read,
    }
    (args.out / "sthr.json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"wrote {args.out / 'sthr.npy'} {frames.shape} (read back in {t_read:.2f} s)")
    return 0


# ------------------------------------------------------------------------------------------------
# Scene
# ------------------------------------------------------------------------------------------------


def cells(length: float, cell: float) -> int:
    """Cells along a side (odd), as ``cells`` in rooms.rs (Rust rounds half away from zero)."""
    n = max(1, int(math.floor(length / cell + 0.5)))
    return n | 1


def grid(c: Quad, nu: int, nv: int) -> tuple[list[Vec3], list[tuple[int, int, int, int]]]:
    """A planar quad c₀…c₃ (counter-clockwise seen from its front) cut into nu × nv quads."""

    def lerp(a: Vec3, b: Vec3, s: float) -> Vec3:
        return (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2]))

    verts: list[Vec3] = []
    for j in range(nv + 1):
        v = j / nv
        a, b = lerp(c[0], c[3], v), lerp(c[1], c[2], v)
        verts.extend(lerp(a, b, i / nu) for i in range(nu + 1))
    faces = [
        (j * (nu + 1) + i, j * (nu + 1) + i + 1, (j + 1) * (nu + 1) + i + 1, (j + 1) * (nu + 1) + i)
        for j in range(nv)
        for i in range(nu)
    ]
    return verts, faces


def room_surfaces(cell: float) -> dict[str, tuple[Quad, int, int]]:
    w, d, h = ROOM_SIZE
    nw, nd, nh = cells(w, cell), cells(d, cell), cells(h, cell)
    return {
        "floor": (((0, 0, 0), (w, 0, 0), (w, d, 0), (0, d, 0)), nw, nd),
        "ceiling": (((0, 0, h), (0, d, h), (w, d, h), (w, 0, h)), nd, nw),
        "front": (((0, 0, 0), (0, 0, h), (w, 0, h), (w, 0, 0)), nh, nw),
        "back": (((0, d, 0), (w, d, 0), (w, d, h), (0, d, h)), nw, nh),
        "left": (((0, 0, 0), (0, d, 0), (0, d, h), (0, 0, h)), nd, nh),
        "right": (((w, 0, 0), (w, 0, h), (w, d, h), (w, d, 0)), nh, nd),
    }


def box_sides(hx: float, hy: float, hz: float, cell: float) -> list[tuple[Quad, int, int]]:
    """The six outward sides of [−hx, hx] × [−hy, hy] × [0, hz], each its own grid (as box_grid)."""
    nx, ny, nz = cells(2 * hx, cell), cells(2 * hy, cell), cells(hz, cell)
    return [
        (((-hx, -hy, 0), (-hx, hy, 0), (hx, hy, 0), (hx, -hy, 0)), ny, nx),
        (((-hx, -hy, hz), (hx, -hy, hz), (hx, hy, hz), (-hx, hy, hz)), nx, ny),
        (((-hx, -hy, 0), (hx, -hy, 0), (hx, -hy, hz), (-hx, -hy, hz)), nx, nz),
        (((-hx, hy, 0), (-hx, hy, hz), (hx, hy, hz), (hx, hy, 0)), nz, nx),
        (((-hx, -hy, 0), (-hx, -hy, hz), (-hx, hy, hz), (-hx, hy, 0)), nz, ny),
        (((hx, -hy, 0), (hx, hy, 0), (hx, hy, hz), (hx, -hy, hz)), ny, nz),
    ]


def mesh_object(bpy: Any, name: str, parts: list[tuple[Quad, int, int]], mat: Any) -> Any:
    verts: list[Vec3] = []
    faces: list[tuple[int, ...]] = []
    for quad, nu, nv in parts:
        v, f = grid(quad, nu, nv)
        base = len(verts)
        verts.extend(v)
        faces.extend(tuple(base + i for i in face) for face in f)
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def diffuse_material(bpy: Any, name: str, rho: Vec3) -> Any:
    from space_time_radiosity.blender import compat  # noqa: PLC0415  (the add-on is on sys.path by now)

    mat = bpy.data.materials.new(name)
    nt = compat.node_tree(mat)  # 4.2 and 4.5 create materials without a node tree
    for node in [n for n in nt.nodes if n.bl_idname != "ShaderNodeOutputMaterial"]:
        nt.nodes.remove(node)
    out = nt.nodes.get("Material Output") or nt.nodes.new("ShaderNodeOutputMaterial")
    bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*rho, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.0  # Lambertian
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (*rho, 1.0)
    return mat


def emission_material(bpy: Any, name: str, radiance: Vec3) -> Any:
    from space_time_radiosity.blender import compat  # noqa: PLC0415

    mat = bpy.data.materials.new(name)
    nt = compat.node_tree(mat)
    for node in [n for n in nt.nodes if n.bl_idname != "ShaderNodeOutputMaterial"]:
        nt.nodes.remove(node)
    out = nt.nodes.get("Material Output") or nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    strength = max(radiance)
    em.inputs["Color"].default_value = (*(c / strength for c in radiance), 1.0)
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def build_scene(bpy: Any, frames: int, cell: float) -> None:
    from mathutils import Vector  # noqa: PLC0415

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, max(1, frames)
    frames = max(1, frames)
    w, d, h = ROOM_SIZE

    for name, (quad, nu, nv) in room_surfaces(cell).items():
        mesh_object(bpy, name, [(quad, nu, nv)], diffuse_material(bpy, name.capitalize(), SURFACE_RHO[name]))

    def u(f: int) -> float:  # Rust frame index f = Blender frame f + 1
        return f / (frames - 1) if frames > 1 else 0.0

    box = mesh_object(bpy, "box", box_sides(0.3, 0.3, 0.6, cell), diffuse_material(bpy, "Box", BOX_RHO))
    for f in (0, frames - 1):
        box.location = (1.0 + 1.6 * u(f), 1.2, 0.0)
        box.rotation_euler = (0.0, 0.0, 0.5 * math.pi * u(f))
        box.keyframe_insert("location", frame=f + 1)
        box.keyframe_insert("rotation_euler", frame=f + 1)
    _linear(box)

    pillar = mesh_object(bpy, "pillar", box_sides(0.15, 0.15, h, cell), diffuse_material(bpy, "Pillar", PILLAR_RHO))
    pillar.location = (3.2, 2.4, 0.0)

    x = w - 0.01  # the panel: 0.6 m along y, 0.4 m high, facing −x, 1 cm in front of the right wall
    mesh_object(
        bpy, "panel", [(((x, 1.2, 1.0), (x, 1.2, 1.4), (x, 1.8, 1.4), (x, 1.8, 1.0)), 2, 3)],
        emission_material(bpy, "Panel", PANEL_EMISSION),
    )

    lamp = bpy.data.lights.new("area_light", "AREA")
    lamp.shape, lamp.size, lamp.energy = "SQUARE", LAMP_SIDE, LAMP_POWER
    if hasattr(lamp, "normalize"):  # 4.5+; before, area lights always spread power over area
        lamp.normalize = True
    lamp_ob = bpy.data.objects.new("area_light", lamp)
    scene.collection.objects.link(lamp_ob)
    lamp_ob.location = (0.5 * w, 0.5 * d, LAMP_HEIGHT)  # an area light emits along its local −Z: down

    spot = bpy.data.lights.new("spot", "SPOT")
    spot.energy = 4.0 * math.pi * SPOT_INTENSITY
    spot.color = (1.0, 0.95, 0.85)
    spot.spot_size = math.radians(40.0)
    spot.spot_blend = 0.2
    spot.shadow_soft_size = 0.0
    if hasattr(spot, "use_soft_falloff"):
        spot.use_soft_falloff = False
    spot_ob = bpy.data.objects.new("spot", spot)
    scene.collection.objects.link(spot_ob)
    spot_ob.location = (0.3, 0.4, 2.2)
    spot_ob.rotation_mode = "QUATERNION"
    for f in range(frames):  # the Rust direction per frame; a spot points along its local −Z
        a = -0.6 + 1.2 * u(f)
        spot_ob.rotation_quaternion = Vector((math.cos(a), math.sin(a) + 0.8, -0.35)).normalized().to_track_quat("-Z", "Y")
        spot_ob.keyframe_insert("rotation_quaternion", frame=f + 1)
    _linear(spot_ob)
    scene.frame_set(1)


def artist_materials(bpy: Any, frames: int) -> None:
    """Every Diffuse BSDF becomes a Principled BSDF with Blender's defaults (specular IOR level
    0.5, roughness 0.5: Cycles' diffuse share, evaluated by a Cycles pass), and the panel's
    emission strength is keyed linearly from 0.5× to 1.5× its value (followed per frame)."""
    from space_time_radiosity.blender import compat  # noqa: PLC0415

    for mat in bpy.data.materials:
        nt = mat.node_tree
        diffuse = [n for n in nt.nodes if n.bl_idname == "ShaderNodeBsdfDiffuse"]
        for d in diffuse:
            p = nt.nodes.new("ShaderNodeBsdfPrincipled")
            p.inputs["Base Color"].default_value = d.inputs["Color"].default_value
            nt.links.new(p.outputs["BSDF"], nt.nodes["Material Output"].inputs["Surface"])
            nt.nodes.remove(d)
        emission = [n for n in nt.nodes if n.bl_idname == "ShaderNodeEmission"]
        for e in emission:
            s = e.inputs["Strength"]
            base = s.default_value
            for frame, k in ((1, 0.5), (max(frames, 2), 1.5)):
                s.default_value = base * k
                s.keyframe_insert("default_value", frame=frame)
            for fc in compat.action_fcurves(nt.animation_data):
                for kp in fc.keyframe_points:
                    kp.interpolation = "LINEAR"


def _linear(ob: Any) -> None:
    from space_time_radiosity.blender import compat  # noqa: PLC0415

    for fc in compat.action_fcurves(ob.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"


# ------------------------------------------------------------------------------------------------
# Output
# ------------------------------------------------------------------------------------------------


def mesh_objects(scene: Any) -> list[Any]:
    """The scene's mesh objects in name order: the vertex order of every .npy the examples write."""
    return sorted((o for o in scene.objects if o.type == "MESH"), key=lambda o: o.name)


def write_mesh_npz(path: Path, objs: list[Any], cell: float) -> None:
    """Topology and frame-1 world positions for ``room_score.py``: per object its vertex count,
    whether it emits and whether it is one of the six room surfaces; face sizes and indices
    (into the concatenated vertex array); the world boxes of the emitters (the panel and the
    area light) and the room's size."""
    names, counts, emissive = [], [], []
    pos, sizes, idx = [], [], []
    base = 0
    for o in objs:
        me = o.data
        co = np.empty(3 * len(me.vertices), np.float64)
        me.vertices.foreach_get("co", co)
        m = np.array(o.matrix_world)  # world positions at the current frame (frame 1)
        co = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        fs = np.empty(len(me.polygons), np.int32)
        me.polygons.foreach_get("loop_total", fs)
        fi = np.empty(len(me.loops), np.int32)
        me.loops.foreach_get("vertex_index", fi)
        names.append(o.name)
        counts.append(len(me.vertices))
        emissive.append(o.name == "panel")
        pos.append(co)
        sizes.append(fs)
        idx.append(fi + base)
        base += len(me.vertices)
    w, d, _ = ROOM_SIZE
    a = 0.5 * LAMP_SIDE
    emitter_boxes = np.array(
        [
            [[w - 0.01, 1.2, 1.0], [w - 0.01, 1.8, 1.4]],  # the panel
            [[0.5 * w - a, 0.5 * d - a, LAMP_HEIGHT], [0.5 * w + a, 0.5 * d + a, LAMP_HEIGHT]],  # the lamp
        ]
    )
    np.savez(
        path,
        names=np.array(names),
        counts=np.array(counts, np.int64),
        emissive=np.array(emissive),
        room_surface=np.array([n in SURFACE_RHO for n in names]),
        room_size=np.array(ROOM_SIZE),
        positions=np.concatenate(pos),
        face_sizes=np.concatenate(sizes),
        face_indices=np.concatenate(idx),
        emitter_boxes=emitter_boxes,
        cell=np.array(cell),
    )


def read_back(bpy: Any, scene: Any, objs: list[Any]) -> np.ndarray:
    """The played-back ``sthr_radiance`` of every frame: (frames, vertices, 3) float32, each
    vertex the mean of its corners."""
    from space_time_radiosity.blender import bake_back  # noqa: PLC0415

    corner_vertex = []
    for o in objs:
        lv = np.empty(len(o.data.loops), np.int64)
        o.data.loops.foreach_get("vertex_index", lv)
        corner_vertex.append(lv)
    n_frames = scene.frame_end - scene.frame_start + 1
    out = np.zeros((n_frames, sum(len(o.data.vertices) for o in objs), 3), np.float32)
    for k in range(n_frames):
        scene.frame_set(scene.frame_start + k)
        dg = bpy.context.evaluated_depsgraph_get()
        base = 0
        for o, lv in zip(objs, corner_vertex):
            nv = len(o.data.vertices)
            ev = o.evaluated_get(dg)
            me = ev.to_mesh()
            try:
                attr = me.attributes.get(bake_back.ATTR)
                if attr is None:
                    raise RuntimeError(f"object '{o.name}' has no '{bake_back.ATTR}' after the bake")
                c = np.empty(4 * len(attr.data), np.float32)
                attr.data.foreach_get("color", c)
                rgb = c.reshape(-1, 4)[:, :3].astype(np.float64)
                if attr.domain == "CORNER":
                    acc = np.zeros((nv, 3))
                    np.add.at(acc, lv, rgb)
                    rgb = acc / np.maximum(np.bincount(lv, minlength=nv), 1)[:, None]
                out[k, base : base + nv] = rgb
            finally:
                ev.to_mesh_clear()
            base += nv
    return out


if __name__ == "__main__":
    raise SystemExit(main())
