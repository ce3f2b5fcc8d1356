"""A closed ρ = 0.5 sphere with an emissive cap, against its closed form (issue 14, issue 15).

Inside a closed sphere every point sees every other with a form factor proportional to its
area, so with a cap of area fraction f emitting E: L_cap = E(1 + f), L_rest = f·E (the mean
radiosity 2fE follows from energy balance alone). Prints, per frame, the relative error of
the cap's and the rest's area-weighted mean radiance, with the faces in their natural order or
shuffled (the clustered solve depends on the order; the geometry does not).

  python examples/bench/sphere_cap.py [--frames 12] [--ramp] [--shuffle SEED] [--no-clustering]
                                      [--threshold 0.05] [--segments 48] [--rings 24] [--two-sided]
"""

from __future__ import annotations

import argparse

import numpy as np
import sthr


def uv_sphere(segments: int, rings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, face sizes and indices of a unit UV sphere, normals out, in a fixed order."""
    theta = np.pi * np.arange(1, rings) / rings
    phi = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack(
        [np.outer(np.sin(theta), np.cos(phi)), np.outer(np.sin(theta), np.sin(phi)), np.outer(np.cos(theta), np.ones(segments))],
        axis=-1,
    ).reshape(-1, 3)
    verts = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    south = len(verts) - 1

    def at(r: int, j: int) -> int:
        return 1 + r * segments + (j % segments)

    faces = [[0, at(0, j + 1), at(0, j)] for j in range(segments)]
    faces += [[at(r, j), at(r, j + 1), at(r + 1, j + 1), at(r + 1, j)] for r in range(rings - 2) for j in range(segments)]
    faces += [[south, at(rings - 2, j), at(rings - 2, j + 1)] for j in range(segments)]
    return verts, np.array([len(f) for f in faces], np.uint32), faces


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--ramp", action="store_true", help="the cap's emission ramps linearly 1 -> 3")
    ap.add_argument("--shuffle", type=int, default=None, help="shuffle the faces with this seed")
    ap.add_argument("--no-clustering", action="store_true")
    ap.add_argument("--two-sided", action="store_true", help="faces receive on both sides")
    ap.add_argument("--threshold", type=float, default=0.05)
    ap.add_argument("--segments", type=int, default=48)
    ap.add_argument("--rings", type=int, default=24)
    a = ap.parse_args()
    verts, sizes, faces = uv_sphere(a.segments, a.rings)
    if a.shuffle is not None:
        order = np.random.default_rng(a.shuffle).permutation(len(faces))
        faces = [faces[i] for i in order]
        sizes = sizes[order]
    poly = [verts[f] for f in faces]
    centres = np.array([p.mean(axis=0) for p in poly])
    areas = np.array([0.5 * np.linalg.norm(sum(np.cross(p[i], p[(i + 1) % len(p)]) for i in range(len(p)))) for p in poly])
    cap = centres[:, 2] > 0.8
    f = areas[cap].sum() / areas.sum()
    n = a.frames
    strength = 1.0 + 2.0 * np.arange(n) / max(n - 1, 1) if a.ramp else np.ones(n)
    emission = np.where(cap[:, None], strength.max(), 0.0) * np.ones((1, 3))
    scene = sthr.Scene(frame_start=1, frame_count=n, fps=24.0)
    scene.add_object(
        "Sphere", verts, sizes, np.concatenate(faces).astype(np.uint32), np.full((len(faces), 3), 0.5), emission,
        np.eye(4)[None], emission_scale=strength / strength.max() if a.ramp else None, two_sided=a.two_sided,
    )
    settings = sthr.Settings(threshold=a.threshold, clustering=not a.no_clustering)
    sol = sthr.solve(scene, settings)
    face_of_corner = np.repeat(np.arange(len(faces)), sizes)
    print(f"cap fraction f = {f:.4f}; {len(faces)} faces; clustering {'off' if a.no_clustering else 'on'}; "
          f"links {sol.stats['links']}, elements {sol.stats['elements']}")
    print("frame  cap error  rest error")
    for k in range(n):
        lum = sol.corner_radiance(0)[k].mean(axis=1)
        face = np.bincount(face_of_corner, lum) / sizes
        e = strength[k]
        cap_err = (face * areas)[cap].sum() / areas[cap].sum() / (e * (1 + f)) - 1
        rest_err = (face * areas)[~cap].sum() / areas[~cap].sum() / (f * e) - 1
        print(f"{k + 1:5d}  {cap_err:+9.4f}  {rest_err:+10.4f}")


if __name__ == "__main__":
    main()
