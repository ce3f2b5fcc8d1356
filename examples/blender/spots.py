#!/usr/bin/env python3
"""The seed paper's SPOTS scene, baked headless with the Space-Time Radiosity add-on.

A closed room with red, blue, green and grey walls (grey floor and ceiling), four boxes on the
floor, and two spotlights hanging from the ceiling that sweep over the walls during the
animation (600 frames at 25 fps by default).  The script builds the scene with bpy, bakes it
with the add-on's operator (export → sthr solve → per-corner colour animation), saves the .blend,
renders two frames in display-radiosity mode with Cycles, and prints the bake time split into
export / solve / bake-back and the saved file size.

Usage::

    .venv/bin/python examples/blender/spots.py --out DIR [--frames N] [--divisions D]
        [--quality PREVIEW|DEFAULT|PRODUCTION] [--basis HAAR|M2|M3] [--threads T]

It runs in every Blender the add-on supports (bpy 4.2 LTS, 4.5 LTS and 5.0): what differs
between them goes through the add-on's ``space_time_radiosity.blender.compat``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Bake the SPOTS scene headless")
    ap.add_argument("--out", type=Path, required=True, help="output directory (created)")
    ap.add_argument("--frames", type=int, default=600, help="number of frames (default 600 = 24 s at 25 fps)")
    ap.add_argument("--divisions", type=int, default=8, help="quads per wall edge (default 8)")
    ap.add_argument("--quality", default="PREVIEW", choices=["PREVIEW", "DEFAULT", "PRODUCTION"])
    ap.add_argument("--basis", default="M2", choices=["HAAR", "M2", "M3"])
    ap.add_argument("--threads", type=int, default=0, help="solver threads (0 = all cores)")
    ap.add_argument("--resolution", type=int, default=96, help="render width in pixels (default 96)")
    ap.add_argument("--samples", type=int, default=8, help="Cycles samples of the two renders")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sthr-spots-"))
    import bpy  # noqa: PLC0415  (after BLENDER_USER_RESOURCES)

    sys.path.insert(0, str(ROOT / "addon"))
    import space_time_radiosity  # noqa: PLC0415

    space_time_radiosity.register()
    try:
        return bake_and_render(bpy, args)
    finally:
        # bpy 4.2 crashes and 4.5 hangs when Python exits with the add-on still registered.
        space_time_radiosity.unregister()


def bake_and_render(bpy, args: argparse.Namespace) -> int:
    from space_time_radiosity import operators  # noqa: PLC0415

    t0 = time.perf_counter()
    build_scene(bpy, args.frames, args.divisions)
    t_build = time.perf_counter() - t0
    scene = bpy.context.scene
    props = scene.sthr
    props.quality = args.quality
    props.time_basis = args.basis
    props.threads = args.threads

    print(
        f"SPOTS: {args.frames} frames at 25 fps, {args.divisions}×{args.divisions} quads per wall "
        f"(scene built in {t_build:.2f} s); baking with {args.basis}, {args.quality} …",
        flush=True,
    )
    t0 = time.perf_counter()
    result = bpy.ops.sthr.bake()
    t_bake = time.perf_counter() - t0
    if result != {"FINISHED"}:
        print(f"bake failed: {result}", file=sys.stderr)
        return 1
    lb = operators.last_bake
    print(
        f"bake: {t_bake:.2f} s total = export {lb['export_s']:.2f} s + solve {lb['solve_s']:.2f} s "
        f"+ bake-back {lb['bake_back_s']:.2f} s"
    )
    print(
        f"      {lb['objects']} objects, {lb['corners']} corners × {lb['frames']} frames, "
        f"holders {lb['holder_bytes'] / 2**20:.1f} MiB"
    )
    for key, value in sorted(lb.get("solver_stats", {}).items()):
        print(f"      solver {key}: {value}")

    blend = args.out / "spots.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=False)
    print(f"saved {blend} ({blend.stat().st_size / 2**20:.1f} MiB, uncompressed)")

    props.display_radiosity = True
    setup_render(bpy, args.resolution, args.samples)
    frames = [scene.frame_start + args.frames // 4, scene.frame_start + (3 * args.frames) // 4]
    for f in frames:
        scene.frame_set(f)
        scene.render.filepath = str(args.out / f"spots_{f:04d}.png")
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        print(f"rendered frame {f} → {scene.render.filepath} in {time.perf_counter() - t0:.2f} s")
    return 0


# ------------------------------------------------------------------------------------------------
# Scene
# ------------------------------------------------------------------------------------------------

ROOM = (5.0, 5.0, 3.0)  # x, y, z extent; floor at z = 0


def material(bpy, name: str, rgb: tuple[float, float, float]):
    from space_time_radiosity.blender import compat  # noqa: PLC0415  (the add-on is on sys.path by now)

    mat = bpy.data.materials.new(name)
    nt = compat.node_tree(mat)  # 4.2 and 4.5 create materials without a node tree
    bsdf = nt.nodes.get("Principled BSDF") or nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    bsdf.inputs["Roughness"].default_value = 1.0
    mat.diffuse_color = (*rgb, 1.0)
    return mat


def grid_cuboid(
    bpy, name: str, size: tuple[float, float, float], center: tuple[float, float, float], cuts: int, inward: bool
):
    """A cuboid whose every side is a cuts×cuts quad grid."""
    import bmesh  # noqa: PLC0415

    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    if cuts > 1:
        bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cuts - 1, use_grid_fill=True)
    for v in bm.verts:
        v.co.x, v.co.y, v.co.z = v.co.x * size[0], v.co.y * size[1], v.co.z * size[2]
    if inward:
        bmesh.ops.reverse_faces(bm, faces=bm.faces[:])
    bm.to_mesh(me)
    bm.free()
    ob = bpy.data.objects.new(name, me)
    ob.location = center
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_scene(bpy, frames: int, divisions: int) -> None:
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    scene.frame_start, scene.frame_end = 1, frames
    sx, sy, sz = ROOM

    room = grid_cuboid(bpy, "Room", ROOM, (0.0, 0.0, sz / 2), divisions, inward=True)
    mats = {
        "grey": material(bpy, "Grey", (0.6, 0.6, 0.6)),
        "red": material(bpy, "Red", (0.75, 0.1, 0.08)),
        "blue": material(bpy, "Blue", (0.08, 0.12, 0.75)),
        "green": material(bpy, "Green", (0.1, 0.7, 0.12)),
    }
    for m in mats.values():
        room.data.materials.append(m)
    slot = {name: i for i, name in enumerate(mats)}
    for poly in room.data.polygons:  # walls by their inward normal
        n = poly.normal
        if n.x < -0.5:
            poly.material_index = slot["red"]  # the +x wall
        elif n.x > 0.5:
            poly.material_index = slot["blue"]  # the −x wall
        elif n.y < -0.5:
            poly.material_index = slot["green"]  # the +y wall
        else:
            poly.material_index = slot["grey"]  # −y wall, floor and ceiling

    box_mat = material(bpy, "Box", (0.7, 0.7, 0.65))
    boxes = [
        ((0.8, 0.8, 0.8), (-1.2, -1.1)),
        ((0.6, 0.6, 1.4), (1.3, -1.0)),
        ((1.0, 0.5, 0.5), (1.0, 1.3)),
        ((0.5, 0.9, 1.0), (-1.3, 1.2)),
    ]
    for i, (size, (x, y)) in enumerate(boxes):
        box = grid_cuboid(bpy, f"Box{i + 1}", size, (x, y, size[2] / 2), max(1, divisions // 4), inward=False)
        box.rotation_euler.z = math.radians(15 * i)
        box.data.materials.append(box_mat)

    # Two spotlights under the ceiling, tilted towards the walls, sweeping round in opposite senses.
    for i, (x, sense) in enumerate(((-0.6, 1.0), (0.6, -1.0))):
        light = bpy.data.lights.new(f"Spot{i + 1}", "SPOT")
        light.energy = 1500.0
        light.spot_size = math.radians(35.0)
        light.spot_blend = 0.2
        light.shadow_soft_size = 0.0
        ob = bpy.data.objects.new(light.name, light)
        scene.collection.objects.link(ob)
        ob.location = (x, 0.0, sz - 0.2)
        ob.rotation_mode = "XYZ"  # R = Rz·Ry·Rx: tilt about X, then sweep about the world Z
        ob.rotation_euler = (math.radians(60.0), 0.0, math.radians(90.0 * i))
        ob.keyframe_insert("rotation_euler", frame=1)
        ob.rotation_euler.z += sense * 2.0 * math.pi
        ob.keyframe_insert("rotation_euler", frame=frames)
        _linear(ob)

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.data.lens = 16.0
    cam.location = (-sx / 2 + 0.3, -sy / 2 + 0.3, sz - 0.4)
    cam.rotation_euler = (math.radians(70.0), 0.0, math.radians(-45.0))
    scene.camera = cam


def _linear(ob) -> None:
    # Layered Actions (channelbags) exist from 4.4 and Action.fcurves is gone in 5.0: the
    # add-on's compat module finds the F-curves in either.
    from space_time_radiosity.blender import compat  # noqa: PLC0415

    for fc in compat.action_fcurves(ob.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"


def setup_render(bpy, width: int, samples: int) -> None:
    scene = bpy.context.scene
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, (width * 3) // 4, 100
    r.image_settings.file_format = "PNG"
    scene.view_settings.view_transform = "Standard"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.max_bounces = 0  # display mode: every surface shows its baked radiance


if __name__ == "__main__":
    raise SystemExit(main())
