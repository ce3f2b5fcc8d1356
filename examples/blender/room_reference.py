#!/usr/bin/env python3
"""The Cycles reference of the lit room: a per-frame Cycles bake of ``room.blend`` to vertex colours.

For every frame of the scene (or those given), Cycles bakes EMIT (one sample: emission needs
no integration) and DIFFUSE (direct + indirect + colour) to a POINT-domain float colour attribute of every mesh object, and their sum
— the outgoing radiance L = Lₑ + ρ·E/π, the quantity the add-on bakes — is written as
``OUT/reference.npy`` (frames × vertices × RGB, float32, mesh objects in name order, as
``room.py`` writes ``sthr.npy``), with the settings and bake time in ``OUT/reference.json``.

Cycles: CPU, ``--samples`` samples per vertex (default 1024), adaptive sampling off, a fixed
seed (``--seed``, not animated: the noise is the same from frame to frame wherever the scene
is), 32 diffuse bounces and no glossy/transmission/volume bounces or caustics, no clamping.
The add-on is not needed: ``room.blend`` is saved before ``room.py`` bakes it.

Usage::

    .venv/bin/python examples/blender/room_reference.py --blend DIR/room.blend --out DIR
        [--samples 1024] [--frames 1,2,3] [--seed 0] [--threads T]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ATTR = "room_reference"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Bake the lit room with Cycles, per frame, to vertex colours")
    ap.add_argument("--blend", type=Path, required=True, help="room.blend written by room.py")
    ap.add_argument("--out", type=Path, required=True, help="output directory (created)")
    ap.add_argument("--samples", type=int, default=1024, help="Cycles samples (default 1024)")
    ap.add_argument("--frames", default="", help="comma-separated frames (default: the scene's range)")
    ap.add_argument("--seed", type=int, default=0, help="Cycles seed (fixed for every frame)")
    ap.add_argument("--threads", type=int, default=0, help="render threads (0 = all cores)")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sthr-room-ref-"))
    import bpy  # noqa: PLC0415  (after BLENDER_USER_RESOURCES)

    bpy.ops.wm.open_mainfile(filepath=str(args.blend))
    scene = bpy.context.scene
    frames = (
        [int(f) for f in args.frames.split(",")]
        if args.frames
        else list(range(scene.frame_start, scene.frame_end + 1))
    )
    configure_cycles(scene, args.samples, args.seed, args.threads)
    objs = sorted((o for o in scene.objects if o.type == "MESH"), key=lambda o: o.name)
    n_verts = sum(len(o.data.vertices) for o in objs)
    print(f"Cycles reference: {len(frames)} frames, {n_verts} vertices, {args.samples} samples", flush=True)

    out = np.zeros((len(frames), n_verts, 3), np.float32)
    per_frame = []
    t_all = time.perf_counter()
    for k, f in enumerate(frames):
        t0 = time.perf_counter()
        out[k] = bake_frame(bpy, scene, objs, f)
        per_frame.append(time.perf_counter() - t0)
        print(f"frame {f}: {per_frame[-1]:.2f} s, mean radiance {out[k].mean():.4f}", flush=True)
    t_bake = time.perf_counter() - t_all
    np.save(args.out / "reference.npy", out)
    info = {
        "frames": frames,
        "vertices": n_verts,
        "samples": args.samples,
        "seed": args.seed,
        "adaptive_sampling": False,
        "bake_s": t_bake,
        "frame_s": per_frame,
    }
    (args.out / "reference.json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"Cycles bake: {t_bake:.2f} s for {len(frames)} frames; wrote {args.out / 'reference.npy'} {out.shape}")
    return 0


def configure_cycles(scene: Any, samples: int, seed: int, threads: int) -> None:
    scene.render.engine = "CYCLES"
    if threads > 0:
        scene.render.threads_mode, scene.render.threads = "FIXED", threads
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_adaptive_sampling = False
    c.seed = seed
    c.use_animated_seed = False
    c.max_bounces = c.diffuse_bounces = 32
    c.glossy_bounces = c.transmission_bounces = c.volume_bounces = 0
    c.transparent_max_bounces = 0
    c.caustics_reflective = c.caustics_refractive = False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.use_denoising = False


def bake_frame(bpy: Any, scene: Any, objs: list[Any], frame: int) -> np.ndarray:
    """EMIT + DIFFUSE(direct, indirect, colour) of every vertex at ``frame``: (vertices, 3)."""
    scene.frame_set(frame)
    for o in scene.objects:
        o.select_set(o in objs)
    for o in objs:
        attrs = o.data.color_attributes
        if ATTR not in attrs:
            attrs.new(ATTR, "FLOAT_COLOR", "POINT")
        attrs.active_color = attrs[ATTR]  # the vertex bake writes the active colour attribute
    bpy.context.view_layer.objects.active = objs[0]  # the bake operator needs an active object
    total = np.zeros((sum(len(o.data.vertices) for o in objs), 3))
    samples = scene.cycles.samples
    # Emission needs no integration: one sample gives it exactly.
    for bake_type, passes, n in (("EMIT", set(), 1), ("DIFFUSE", {"DIRECT", "INDIRECT", "COLOR"}, samples)):
        scene.cycles.samples = n
        result = bpy.ops.object.bake(type=bake_type, pass_filter=passes, target="VERTEX_COLORS")
        if result != {"FINISHED"}:
            raise RuntimeError(f"Cycles {bake_type} bake of frame {frame} failed: {result}")
        base = 0
        for o in objs:
            nv = len(o.data.vertices)
            buf = np.empty(4 * nv, np.float32)
            o.data.attributes[ATTR].data.foreach_get("color", buf)
            total[base : base + nv] += buf.reshape(-1, 4)[:, :3]
            base += nv
    scene.cycles.samples = samples
    return total.astype(np.float32)


if __name__ == "__main__":
    raise SystemExit(main())
