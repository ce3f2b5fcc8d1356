"""Scene builders shared by the tests (importable from a subprocess too)."""

from __future__ import annotations

import numpy as np

import sthr

IDENTITY = np.eye(4)

# Corners of the unit cube, and its six sides as (vertex indices, inward normal).
CUBE_VERTICES = np.array(
    [[x, y, z] for z in (0.0, 1.0) for y in (0.0, 1.0) for x in (0.0, 1.0)], dtype=np.float64
)
_SIDES = [
    ((0, 1, 3, 2), (0, 0, 1)),  # z = 0, floor
    ((4, 5, 7, 6), (0, 0, -1)),  # z = 1, ceiling
    ((0, 1, 5, 4), (0, 1, 0)),  # y = 0
    ((2, 3, 7, 6), (0, -1, 0)),  # y = 1
    ((0, 2, 6, 4), (1, 0, 0)),  # x = 0
    ((1, 3, 7, 5), (-1, 0, 0)),  # x = 1
]


def _orient(pts: np.ndarray, idx: list[int], inward) -> list[int]:
    """Order a quad's corners counter-clockwise seen from the side ``inward`` points to."""
    p = pts[idx]
    n = np.cross(p[1] - p[0], p[2] - p[0])
    return idx if np.dot(n, inward) > 0 else idx[::-1]


def closed_box_arrays():
    """Six inward-facing quads of the unit cube: (vertices, face_sizes, face_indices)."""
    indices = []
    for idx, inward in _SIDES:
        indices.extend(_orient(CUBE_VERTICES, list(idx), np.array(inward, float)))
    return CUBE_VERTICES.copy(), np.full(6, 4, dtype=np.uint32), np.array(indices, np.uint32)


def face_normals(vertices, face_sizes, face_indices):
    """Unit normals (right-hand rule on the first three corners) per face."""
    out, off = [], 0
    for n in face_sizes:
        p = vertices[face_indices[off : off + n]]
        c = np.cross(p[1] - p[0], p[2] - p[0])
        out.append(c / np.linalg.norm(c))
        off += n
    return np.array(out)


def closed_box_scene(frames: int = 3, emission: float = 1.0, rho: float = 0.5, **kw) -> sthr.Scene:
    """The closed-box furnace: uniform emission Le and reflectance rho on every inner face,
    so that the exact radiance is Le / (1 - rho) everywhere."""
    v, fs, fi = closed_box_arrays()
    scene = sthr.Scene(frame_start=1, frame_count=frames, fps=24.0)
    scene.add_object(
        "Box",
        v,
        fs,
        fi,
        np.full((6, 3), rho),
        np.full((6, 3), emission),
        IDENTITY,
        **kw,
    )
    return scene


def grid_box_arrays(n: int, size: float = 4.0):
    """A closed box of side ``size`` whose six inner sides are each split into n×n quads."""
    verts: list[list[float]] = []
    indices: list[int] = []
    t = np.linspace(0.0, size, n + 1)
    for axis in range(3):
        for level, inward in ((0.0, 1.0), (size, -1.0)):
            a, b = [k for k in range(3) if k != axis]
            base = len(verts)
            for i in range(n + 1):
                for j in range(n + 1):
                    p = [0.0, 0.0, 0.0]
                    p[axis], p[a], p[b] = level, t[i], t[j]
                    verts.append(p)
            normal = np.zeros(3)
            normal[axis] = inward
            arr = np.array(verts)
            for i in range(n):
                for j in range(n):
                    q = [
                        base + i * (n + 1) + j,
                        base + (i + 1) * (n + 1) + j,
                        base + (i + 1) * (n + 1) + j + 1,
                        base + i * (n + 1) + j + 1,
                    ]
                    indices.extend(_orient(arr, q, normal))
    faces = 6 * n * n
    return np.array(verts), np.full(faces, 4, np.uint32), np.array(indices, np.uint32)


def large_animated_scene(n: int = 6, frames: int = 96) -> sthr.Scene:
    """A big job: an n×n-per-side room lit by a moving spot and point light, with a cube that
    moves through it, over many frames (meant to take far longer than the cancel tests wait)."""
    scene = sthr.Scene(frame_start=1, frame_count=frames, fps=24.0)
    v, fs, fi = grid_box_arrays(n)
    faces = len(fs)
    emission = np.zeros((faces, 3))
    emission[: n * n] = 0.5  # one side glows
    rng = np.random.default_rng(7)
    rho = rng.uniform(0.3, 0.8, size=(faces, 3))
    scene.add_object("Room", v, fs, fi, rho, emission, IDENTITY)
    cv, cfs, cfi = closed_box_arrays()
    cfi = cfi.reshape(6, 4)[:, ::-1].ravel()  # outward-facing cube
    mats = np.repeat(IDENTITY[None], frames, axis=0)
    t = np.linspace(0.0, 1.0, frames)
    mats[:, 0, 3] = 0.5 + 2.5 * t
    mats[:, 1, 3] = 1.5
    mats[:, 2, 3] = 0.5 + np.sin(np.pi * t)
    scene.add_object("Mover", cv, cfs, cfi, np.full((6, 3), 0.7), np.zeros((6, 3)), mats)
    pos = np.stack([1.0 + 2.0 * t, 2.0 + 0 * t, 3.5 + 0 * t], axis=1)
    scene.add_point_light("Lamp", pos, (1.0, 0.9, 0.8), np.linspace(10.0, 40.0, frames))
    scene.add_spot_light(
        "Spot", (2.0, 2.0, 3.9), np.stack([np.cos(4 * t), np.sin(4 * t), -2 + 0 * t], 1),
        (1, 1, 1), 50.0, cone_angle=0.8, blend=0.2,
    )
    return scene
