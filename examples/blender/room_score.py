#!/usr/bin/env python3
"""Score a bake of the lit room against a reference, at the room's flat interior vertices.

Inputs (written by ``room.py`` and ``room_reference.py``; numpy only, no bpy):
``room_mesh.npz`` (topology and frame-1 world positions), a bake and a reference, each
(frames × vertices × RGB) in the same vertex order (the mesh objects in name order).

**Scored vertices** ("flat interior"): a vertex is kept when all of

1. its object is not an emitter (the panel; the area light is not a mesh);
2. it lies on no boundary edge of its mesh (an edge of one face only).  Every room surface, and
   every side of the box and the pillar, is its own grid, so this drops the room's edges and
   corners and the edges of the box and pillar;
3. the faces around it are coplanar (their normals within 1°);
4. it is not a contact vertex: a vertex of the box or pillar within 1 mm of a room plane (the
   box's bottom on the floor, the pillar's ends on the floor and ceiling);
5. it lies more than ``--emitter-margin`` (default 5 cm) from the box of an emitter (the panel
   and the area light): this drops the wall behind the panel (a 1 cm gap that Cycles' two-sided
   emitters light) and the ceiling above the area light (2 cm).

**Metrics** over the scored vertices, every frame and every channel, with b the bake, r the
reference and r̄ the reference's mean:

- relative L1 = Σ|b − r| / Σ|r|;
- relative RMS = sqrt(mean (b − r)²) / r̄;
- flicker in excess of the reference's = (F(b) − F(r)) / r̄, where F(x) is the mean over
  vertices, channels and frames t = 2 … T−1 of |x(t+1) − 2·x(t) + x(t−1)| (the second
  difference in time: zero for a colour changing linearly, large for a frame-to-frame jitter).
  The reference's own F(r) / r̄ is printed beside it: real changes (the moving box, the sweeping
  spot) are in both and cancel; a positive excess is jitter the bake adds.  Needs ≥ 3 frames
  (else NaN).

Usage::

    python examples/blender/room_score.py --mesh DIR/room_mesh.npz --bake DIR/sthr.npy
        --reference DIR/reference.npy [--emitter-margin 0.05] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

CONTACT = 1e-3  # m
COPLANAR_COS = math.cos(math.radians(1.0))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Score a room bake against a reference at flat interior vertices")
    ap.add_argument("--mesh", type=Path, required=True, help="room_mesh.npz written by room.py")
    ap.add_argument("--bake", type=Path, required=True, help="the bake: frames × vertices × 3 (.npy)")
    ap.add_argument("--reference", type=Path, required=True, help="the reference: frames × vertices × 3 (.npy)")
    ap.add_argument("--emitter-margin", type=float, default=0.05, help="metres kept clear of emitters")
    ap.add_argument("--json", type=Path, help="also write the scores here")
    return ap.parse_args(argv)


def face_normals(pos: np.ndarray, sizes: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Unit normals of polygons (Newell's method), (faces, 3)."""
    face_of = np.repeat(np.arange(len(sizes)), sizes)
    starts = np.cumsum(sizes) - sizes
    nxt = np.arange(len(idx)) + 1
    nxt[np.cumsum(sizes) - 1] = starts  # each face's last corner wraps to its first
    a, b = pos[idx], pos[idx[nxt]]
    cross = np.cross(a, b)
    n = np.zeros((len(sizes), 3))
    np.add.at(n, face_of, cross)
    return n / np.maximum(np.linalg.norm(n, axis=1), 1e-30)[:, None]


def flat_interior(mesh: dict[str, np.ndarray], emitter_margin: float) -> np.ndarray:
    """Boolean mask of the scored vertices (module docstring, rules 1–5)."""
    pos = np.asarray(mesh["positions"], np.float64)
    sizes = np.asarray(mesh["face_sizes"], np.int64)
    idx = np.asarray(mesh["face_indices"], np.int64)
    counts = np.asarray(mesh["counts"], np.int64)
    nv = len(pos)
    obj = np.repeat(np.arange(len(counts)), counts)
    keep = ~np.asarray(mesh["emissive"], bool)[obj]  # rule 1

    # rule 2: vertices of boundary edges (edges of one face)
    starts = np.cumsum(sizes) - sizes
    nxt = np.arange(len(idx)) + 1
    nxt[np.cumsum(sizes) - 1] = starts
    edges = np.sort(np.stack([idx, idx[nxt]], axis=1), axis=1)
    uniq, uses = np.unique(edges, axis=0, return_counts=True)
    boundary = np.zeros(nv, bool)
    boundary[uniq[uses == 1].ravel()] = True
    keep &= ~boundary

    # rule 3: incident face normals within 1° of their mean
    fn = face_normals(pos, sizes, idx)
    face_of = np.repeat(np.arange(len(sizes)), sizes)
    mean_n = np.zeros((nv, 3))
    np.add.at(mean_n, idx, fn[face_of])
    mean_n /= np.maximum(np.linalg.norm(mean_n, axis=1), 1e-30)[:, None]
    worst = np.ones(nv)
    np.minimum.at(worst, idx, np.einsum("ij,ij->i", fn[face_of], mean_n[idx]))
    keep &= worst >= COPLANAR_COS

    # rule 4: box and pillar vertices touching a room plane
    size = np.asarray(mesh["room_size"], np.float64)
    on_plane = ((np.abs(pos) < CONTACT) | (np.abs(pos - size) < CONTACT)).any(axis=1)
    keep &= ~(on_plane & ~np.asarray(mesh["room_surface"], bool)[obj])

    # rule 5: away from the emitters' boxes
    for lo, hi in np.asarray(mesh["emitter_boxes"], np.float64):
        gap = np.maximum(np.maximum(lo - pos, pos - hi), 0.0)
        keep &= np.linalg.norm(gap, axis=1) > emitter_margin
    return keep


def second_difference(x: np.ndarray) -> float:
    """Mean |x(t+1) − 2x(t) + x(t−1)| over frames, vertices and channels (NaN below 3 frames)."""
    if x.shape[0] < 3:
        return float("nan")
    return float(np.abs(x[2:] - 2.0 * x[1:-1] + x[:-2]).mean())


def score(bake: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """The metrics of the module docstring at the vertices of ``mask``."""
    if bake.shape != ref.shape:
        raise ValueError(f"bake {bake.shape} and reference {ref.shape} differ in shape")
    if bake.shape[1] != len(mask):
        raise ValueError(f"{bake.shape[1]} vertices in the bakes, {len(mask)} in the mesh")
    b = bake[:, mask].astype(np.float64)
    r = ref[:, mask].astype(np.float64)
    mean_r = float(r.mean())
    diff = b - r
    fb, fr = second_difference(b), second_difference(r)
    return {
        "frames": int(b.shape[0]),
        "vertices_scored": int(mask.sum()),
        "vertices_total": int(len(mask)),
        "mean_reference": mean_r,
        "mean_bake": float(b.mean()),
        "l1": float(np.abs(diff).sum() / np.abs(r).sum()),
        "rms": float(np.sqrt((diff**2).mean()) / mean_r),
        "flicker_excess": (fb - fr) / mean_r,
        "flicker_bake": fb / mean_r,
        "flicker_reference": fr / mean_r,
        "l1_per_frame": [float(np.abs(diff[k]).sum() / np.abs(r[k]).sum()) for k in range(b.shape[0])],
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    with np.load(args.mesh) as z:
        mesh = {k: z[k] for k in z.files}
    mask = flat_interior(mesh, args.emitter_margin)
    s = score(np.load(args.bake), np.load(args.reference), mask)
    print(f"scored {s['vertices_scored']} flat interior vertices of {s['vertices_total']}, {s['frames']} frames")
    print(f"mean radiance: bake {s['mean_bake']:.4f}, reference {s['mean_reference']:.4f}")
    print(f"relative L1  Σ|b−r|/Σ|r|           : {s['l1']:.4f}")
    print(f"relative RMS √mean(b−r)² / mean r  : {s['rms']:.4f}")
    print(
        f"flicker excess (F(b)−F(r)) / mean r : {s['flicker_excess']:.4f}   "
        f"(F = mean |2nd time difference|; bake {s['flicker_bake']:.4f}, reference {s['flicker_reference']:.4f})"
    )
    print("L1 per frame: " + " ".join(f"{v:.4f}" for v in s["l1_per_frame"]))
    if args.json:
        args.json.write_text(json.dumps(s, indent=1) + "\n")
    finite = all(math.isfinite(s[k]) for k in ("l1", "rms"))
    return 0 if finite else 1


if __name__ == "__main__":
    sys.exit(main())
