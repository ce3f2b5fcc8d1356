"""Cycles as the peer baseline of `sthr bench` (docs/benchmarks.md).

Builds an sthr scene (JSON, `sthr export --scene NAME FILE.json`) in Blender, bakes it frame by
frame with Cycles to a colour attribute (EMIT + DIFFUSE with direct, indirect and colour; adaptive
sampling off) at several sample counts and once at a high sample count as an independent reference,
and writes the same CSV columns as `sthr bench` (method = cycles_<spp>).

Every input face (quads only) becomes its own (2n+1)×(2n+1) vertex grid, so the vertices with odd
indices sit exactly on `sthr bench --grid n`'s sample points ((i+½)/n, (j+½)/n) in the face's
bilinear parameters, away from edges, and no vertex is shared between input faces.

Outputs in --out: clip.json (the scene clip that was baked: run `sthr bench --scenes clip.json
--external-reference reference.npy --grid n` on it), reference.npy (frames × points × 3, float32,
the high-sample bake), samples_cycles_<spp>.npy, runs.csv, series.csv (the probe point over time).

Run with the project's venv (bpy 5.0.1):
  .venv/bin/python examples/bench/cycles_peer.py --scene-json out/cornell.json --frames 8 \
      --stride 6 --grid 4 --spp 4,16,64,256 --ref-spp 2048 --out out/cycles_cornell
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

COLUMNS = (
    "scene,frames,method,order,threshold,min_area_fraction,spp,time_s,refine_s,peak_mem_mb,model_mem_mb,"
    "elements,leaves,links,light_links,rays,interactions,iterations,converged,grid_l1_mean,grid_l1_max,"
    "grid_l2_mean,grid_l2_max,flicker_mean,flicker_max,tv_ratio,negative_fraction,corner_l1_mean,"
    "corner_l1_max,corner_l2_mean,corner_l2_max,corner_flicker_mean,jump_half,jump_max,threads,load_avg"
).split(",")


def clip_scene(scene: dict, frames: int, stride: int) -> dict:
    """The first `frames` frames of every `stride`-th frame, at the same times (fps / stride)."""
    n = scene["frames"]["count"]
    picks = list(range(0, n, stride))[:frames]
    out = json.loads(json.dumps(scene))
    out["frames"]["count"] = len(picks)
    out["frames"]["fps"] = scene["frames"]["fps"] / stride

    def sub(track):
        return [track[i] for i in picks] if len(track) == n and n > 1 else track

    for o in out["objects"]:
        o["world_from_object"] = sub(o["world_from_object"])
        if o.get("emission_scale"):
            o["emission_scale"] = sub(o["emission_scale"])
    for light in out.get("lights", []):
        for key in ("position", "direction", "color", "intensity"):
            if key in light:
                light[key] = sub(light[key])
    return out


def track(values, i):
    return values[0] if len(values) == 1 else values[min(i, len(values) - 1)]


def faces_of(obj: dict):
    """(face index, corner positions in object space) of every face."""
    mesh = obj["mesh"]
    pos, off = mesh["positions"], 0
    for fi, size in enumerate(mesh["face_sizes"]):
        idx = mesh["face_indices"][off : off + size]
        off += size
        yield fi, [np.array(pos[v], dtype=float) for v in idx]


def polygon_area(pts) -> float:
    s = np.zeros(3)
    for i in range(1, len(pts) - 1):
        s += np.cross(pts[i] - pts[0], pts[i + 1] - pts[0])
    return 0.5 * float(np.linalg.norm(s))


def grid_weights(scene: dict, n: int) -> np.ndarray:
    """Area weight of every sample point, in `sthr bench`'s order (0 on emitting faces)."""
    w = []
    for obj in scene["objects"]:
        m = np.array(obj["world_from_object"][0], dtype=float)
        for fi, pts in faces_of(obj):
            if len(pts) != 4:
                sys.exit(f"{obj['name']} face {fi}: only quads are supported by this script")
            world = [m[:3, :3] @ p + m[:3, 3] for p in pts]
            emits = any(c > 0 for c in obj["emission"][fi])
            a = polygon_area(world)
            w.extend([0.0 if emits or a <= 1e-12 else a / (n * n)] * (n * n))
    return np.array(w)


def lum(x: np.ndarray) -> np.ndarray:
    return x.mean(axis=-1)


def grid_errors(a: np.ndarray, r: np.ndarray, w: np.ndarray) -> dict:
    """The same measures as `sthr bench` (rust/sthr-cli/src/bench/metrics.rs, grid_errors)."""
    keep = w > 0
    x, y, w = lum(a)[:, keep], lum(r)[:, keep], w[keep]
    l1 = (w * np.abs(x - y)).sum(1) / np.maximum((w * np.abs(y)).sum(1), 1e-300)
    l2 = np.sqrt((w * (x - y) ** 2).sum(1) / np.maximum((w * y**2).sum(1), 1e-300))
    dx, dy = np.diff(x, axis=0), np.diff(y, axis=0)
    fl = (w * np.abs(dx - dy)).sum(1) / np.maximum((w * np.abs(y[:-1])).sum(1), 1e-300)
    tv_a, tv_r = (w * np.abs(dx)).sum(), (w * np.abs(dy)).sum()
    return {
        "grid_l1_mean": l1.mean(),
        "grid_l1_max": l1.max(),
        "grid_l2_mean": l2.mean(),
        "grid_l2_max": l2.max(),
        "flicker_mean": fl.mean() if len(fl) else 0.0,
        "flicker_max": fl.max() if len(fl) else 0.0,
        "tv_ratio": tv_a / tv_r - 1.0 if tv_r > 0 else float("nan"),
        "negative_fraction": float((x < 0).mean()),
    }


def auto_probe(r: np.ndarray, w: np.ndarray) -> int:
    """The point whose reference varies most in time relative to its mean (as `sthr bench`)."""
    y = lum(r)
    m, sd = y.mean(0), y.std(0)
    top = m[w > 0].max()
    ok = (w > 0) & (m >= 0.1 * top) & (m > 0)
    score = np.where(ok, sd / np.where(m > 0, m, 1), -1)
    return int(np.argmax(score))


# --------------------------------------------------------------------------------------------
# Blender


def build(bpy, scene: dict, n: int):
    """Objects with per-face vertex grids, materials, lights; returns (objects, sample index)."""
    import mathutils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    world = bpy.data.worlds.new("black")
    if world.node_tree is None:
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Color"].default_value = (0, 0, 0, 1)
        bg.inputs["Strength"].default_value = 0.0
    sc.world = world
    materials: dict[tuple, object] = {}

    def material(rho, le):
        key = (tuple(rho), tuple(le))
        if key in materials:
            return materials[key]
        mat = bpy.data.materials.new(f"m{len(materials)}")
        if not mat.node_tree:
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        dif = nt.nodes.new("ShaderNodeBsdfDiffuse")
        dif.inputs["Color"].default_value = (*rho, 1.0)
        surface = dif.outputs[0]
        if any(c > 0 for c in le):
            # One-sided emitter (sthr faces emit on their front side only).
            em = nt.nodes.new("ShaderNodeEmission")
            em.inputs["Color"].default_value = (*le, 1.0)
            em.inputs["Strength"].default_value = 1.0
            geo = nt.nodes.new("ShaderNodeNewGeometry")
            mix = nt.nodes.new("ShaderNodeMixShader")
            nt.links.new(geo.outputs["Backfacing"], mix.inputs["Fac"])
            nt.links.new(em.outputs[0], mix.inputs[1])
            add = nt.nodes.new("ShaderNodeAddShader")
            nt.links.new(dif.outputs[0], add.inputs[0])
            nt.links.new(mix.outputs[0], add.inputs[1])
            surface = add.outputs[0]
            mat.cycles.emission_sampling = "FRONT"
        nt.links.new(surface, out.inputs["Surface"])
        materials[key] = mat
        return mat

    objs, samples = [], []
    w1 = 2 * n + 1
    for obj in scene["objects"]:
        verts, faces, mat_idx, mats = [], [], [], []
        for fi, pts in faces_of(obj):
            base = len(verts)
            p0, p1, p2, p3 = pts
            for b in range(w1):
                v = b / (2 * n)
                for a in range(w1):
                    u = a / (2 * n)
                    p = (1 - u) * (1 - v) * p0 + u * (1 - v) * p1 + u * v * p2 + (1 - u) * v * p3
                    verts.append(tuple(p))
            m = material(obj["reflectance"][fi], obj["emission"][fi])
            if m not in mats:
                mats.append(m)
            for b in range(2 * n):
                for a in range(2 * n):
                    k = base + b * w1 + a
                    faces.append((k, k + 1, k + 1 + w1, k + w1))
                    mat_idx.append(mats.index(m))
            for j in range(n):
                for i in range(n):
                    samples.append((len(objs), base + (2 * j + 1) * w1 + (2 * i + 1)))
        me = bpy.data.meshes.new(obj["name"])
        me.from_pydata(verts, [], faces)
        for m in mats:
            me.materials.append(m)
        me.polygons.foreach_set("material_index", mat_idx)
        me.update()
        attr = me.color_attributes.new("cycles_bake", "FLOAT_COLOR", "POINT")
        me.color_attributes.active_color = attr
        ob = bpy.data.objects.new(obj["name"], me)
        sc.collection.objects.link(ob)
        objs.append((ob, obj))
    lights = []
    for light in scene.get("lights", []):
        kind = light["kind"]["type"]
        data = bpy.data.lights.new(light["name"], {"point": "POINT", "spot": "SPOT", "sun": "SUN"}[kind])
        if kind == "spot":
            data.spot_size = light["kind"]["cone_angle"]
            data.spot_blend = light["kind"]["blend"]
        if kind == "sun":
            data.angle = 0.0
        else:
            data.shadow_soft_size = 0.0
            if hasattr(data, "use_soft_falloff"):
                data.use_soft_falloff = False
        ob = bpy.data.objects.new(light["name"], data)
        sc.collection.objects.link(ob)
        lights.append((ob, light, kind))

    def place(frame: int):
        for ob, obj in objs:
            ob.matrix_world = mathutils.Matrix(track(obj["world_from_object"], frame))
        for ob, light, kind in lights:
            inten = track(light["intensity"], frame)
            ob.data.energy = inten if kind == "sun" else inten * 4.0 * math.pi
            ob.data.color = track(light["color"], frame)
            d = mathutils.Vector(track(light["direction"], frame)) if light.get("direction") else None
            rot = d.to_track_quat("-Z", "Y").to_matrix().to_4x4() if d is not None else mathutils.Matrix()
            pos = mathutils.Vector(track(light["position"], frame)) if light.get("position") else mathutils.Vector()
            ob.matrix_world = mathutils.Matrix.Translation(pos) @ rot
        bpy.context.view_layer.update()

    return objs, samples, place


def bake_all(bpy, objs, samples, place, frames: int, spp: int, seed: int):
    """(frames × points × 3 radiance, seconds spent baking)."""
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    c = sc.cycles
    c.device = "CPU"
    c.use_adaptive_sampling = False
    c.max_bounces = c.diffuse_bounces = 16
    c.glossy_bounces = c.transmission_bounces = c.volume_bounces = 0
    c.transparent_max_bounces = 0
    c.caustics_reflective = c.caustics_refractive = False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.seed = seed
    for ob, _ in objs:
        ob.select_set(True)
    bpy.context.view_layer.objects.active = objs[0][0]
    out = np.zeros((frames, len(samples), 3), dtype=np.float32)
    spent = 0.0
    bufs = [np.zeros(len(ob.data.vertices) * 4, dtype=np.float32) for ob, _ in objs]
    obj_idx = np.array([s[0] for s in samples])
    vert_idx = np.array([s[1] for s in samples])
    for f in range(frames):
        place(f)
        total = [np.zeros((len(ob.data.vertices), 3)) for ob, _ in objs]
        for kind, n_samples in (("EMIT", 1), ("DIFFUSE", spp)):
            c.samples = n_samples
            t = time.perf_counter()
            if kind == "EMIT":
                bpy.ops.object.bake(type="EMIT", target="VERTEX_COLORS")
            else:
                bpy.ops.object.bake(
                    type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT", "COLOR"}, target="VERTEX_COLORS"
                )
            spent += time.perf_counter() - t
            for k, (ob, _) in enumerate(objs):
                ob.data.attributes["cycles_bake"].data.foreach_get("color", bufs[k])
                total[k] += bufs[k].reshape(-1, 4)[:, :3]
        for k in range(len(objs)):
            sel = obj_idx == k
            out[f, sel] = total[k][vert_idx[sel]]
    return out, spent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene-json", required=True, type=Path)
    ap.add_argument("--frames", type=int, default=6, help="frames of the clip")
    ap.add_argument("--stride", type=int, default=1, help="take every K-th frame of the scene")
    ap.add_argument("--grid", type=int, default=4, help="n of sthr bench --grid n")
    ap.add_argument("--spp", default="4,16,64,256", help="sample counts of the runs")
    ap.add_argument("--ref-spp", type=int, default=2048, help="samples of the reference bake")
    ap.add_argument("--ref-seed", type=int, default=7919, help="seed of the reference (runs use 0)")
    ap.add_argument("--out", type=Path, default=Path("out/cycles"))
    ap.add_argument("--reuse-reference", action="store_true",
                    help="load OUT/reference.npy (and its time from OUT/reference_time.txt) instead of baking it again")
    args = ap.parse_args()

    import bpy

    args.out.mkdir(parents=True, exist_ok=True)
    full = json.loads(args.scene_json.read_text())
    scene = clip_scene(full, args.frames, args.stride)
    (args.out / "clip.json").write_text(json.dumps(scene))
    frames = scene["frames"]["count"]
    w = grid_weights(scene, args.grid)
    objs, samples, place = build(bpy, scene, args.grid)
    assert len(samples) == len(w)
    label = "clip"
    print(f"[cycles_peer] {args.scene_json} → {frames} frames (stride {args.stride}), {len(w)} points, "
          f"{sum(len(ob.data.vertices) for ob, _ in objs)} vertices, load {os.getloadavg()[0]:.2f}", flush=True)

    ref_file, ref_time_file = args.out / "reference.npy", args.out / "reference_time.txt"
    if args.reuse_reference and ref_file.exists():
        ref = np.load(ref_file)
        if ref.shape != (frames, len(w), 3):
            sys.exit(f"{ref_file}: shape {ref.shape}, expected {(frames, len(w), 3)}")
        t_ref = float(ref_time_file.read_text()) if ref_time_file.exists() else float("nan")
    else:
        ref, t_ref = bake_all(bpy, objs, samples, place, frames, args.ref_spp, args.ref_seed)
        np.save(ref_file, ref)
        ref_time_file.write_text(f"{t_ref:.4f}\n")
    print(f"[cycles_peer] reference {args.ref_spp} spp: {t_ref:.1f} s", flush=True)
    probe = auto_probe(ref, w)
    fps = scene["frames"]["fps"]
    rows, series = [], []

    def row(method, spp, secs, err):
        r = dict.fromkeys(COLUMNS, "")
        r.update(scene=label, frames=frames, method=method, spp=spp, time_s=f"{secs:.4f}",
                 peak_mem_mb=f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f}",
                 threads=os.cpu_count(), load_avg=f"{os.getloadavg()[0]:.2f}")
        r.update({k: f"{v:.6e}" for k, v in err.items()})
        return r

    def add_series(method, spp, data):
        for f in range(frames):
            series.append([label, method, 0, spp, probe, f, f"{f / fps:.5f}", *(f"{x:.6e}" for x in data[f, probe])])

    rows.append(row(f"cycles_ref_{args.ref_spp}", args.ref_spp, t_ref, grid_errors(ref, ref, w)))
    add_series(f"cycles_ref_{args.ref_spp}", args.ref_spp, ref)
    for spp in [int(s) for s in args.spp.split(",")]:
        got, secs = bake_all(bpy, objs, samples, place, frames, spp, 0)
        np.save(args.out / f"samples_cycles_{spp}.npy", got)
        e = grid_errors(got, ref, w)
        print(f"[cycles_peer] cycles {spp:>5} spp: {secs:7.2f} s  L1 {e['grid_l1_mean']:.4f}  "
              f"L2 {e['grid_l2_mean']:.4f}  flicker {e['flicker_mean']:.4f}", flush=True)
        rows.append(row(f"cycles_{spp}", spp, secs, e))
        add_series(f"cycles_{spp}", spp, got)
    with open(args.out / "runs.csv", "w", newline="") as fh:
        wr = csv.DictWriter(fh, COLUMNS)
        wr.writeheader()
        wr.writerows(rows)
    with open(args.out / "series.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow("scene,method,order,threshold,point,frame,time_s,r,g,b".split(","))
        wr.writerows(series)
    print(f"[cycles_peer] wrote {args.out}/{{clip.json,reference.npy,runs.csv,series.csv}}; next:\n"
          f"  target/release/sthr bench --scenes {args.out}/clip.json --external-reference "
          f"{args.out}/reference.npy --grid {args.grid} --out {args.out}/sthr")


if __name__ == "__main__":
    main()
