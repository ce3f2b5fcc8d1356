"""Face layout shared by the exporter and the bake-back.

The solver takes triangles and quads.  Blender meshes may also hold n-gons, so every polygon with
more than four corners is replaced by its loop triangles, and each solver corner remembers the
Blender loop (face corner) it came from.  The bake-back uses that map to turn the solver's
per-corner radiance into one value per loop: a loop that several n-gon triangles share gets the
mean of their corner values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FaceLayout", "build_face_layout", "corner_to_loop_values", "face_areas"]


@dataclass(frozen=True)
class FaceLayout:
    """Solver faces of one mesh and their link to Blender's loops.

    Attributes:
        face_sizes: (F,) number of corners of each solver face, 3 or 4.
        face_indices: (ΣF,) vertex index of each solver corner.
        corner_loops: (ΣF,) Blender loop index of each solver corner.
        face_polygons: (F,) Blender polygon index each solver face came from.
        loop_count: number of loops of the Blender mesh.
    """

    face_sizes: np.ndarray
    face_indices: np.ndarray
    corner_loops: np.ndarray
    face_polygons: np.ndarray
    loop_count: int

    @property
    def is_identity(self) -> bool:
        """True when solver corners are exactly the mesh's loops, in loop order."""
        return len(self.corner_loops) == self.loop_count and bool(
            np.array_equal(self.corner_loops, np.arange(self.loop_count))
        )


def build_face_layout(
    loop_vertices: np.ndarray,
    poly_loop_start: np.ndarray,
    poly_loop_total: np.ndarray,
    tri_loops: np.ndarray,
    tri_polygons: np.ndarray,
) -> FaceLayout:
    """Keep triangles and quads as they are; replace n-gons by their loop triangles.

    Args:
        loop_vertices: (L,) vertex index of each loop (``mesh.loops[...].vertex_index``).
        poly_loop_start: (P,) first loop of each polygon.
        poly_loop_total: (P,) loop count of each polygon.
        tri_loops: (T, 3) loops of each loop triangle (``mesh.loop_triangles[...].loops``).
        tri_polygons: (T,) polygon of each loop triangle.
    """
    loop_vertices = np.asarray(loop_vertices, dtype=np.int64)
    start = np.asarray(poly_loop_start, dtype=np.int64)
    total = np.asarray(poly_loop_total, dtype=np.int64)
    tri_loops = np.asarray(tri_loops, dtype=np.int64).reshape(-1, 3)
    tri_polygons = np.asarray(tri_polygons, dtype=np.int64)

    small = total <= 4
    small_polys = np.flatnonzero(small)
    small_total = total[small]
    # Loops of the kept polygons, polygon by polygon.
    first = np.repeat(start[small], small_total)
    offset = np.arange(int(small_total.sum())) - np.repeat(np.cumsum(small_total) - small_total, small_total)
    small_loops = first + offset
    # Loop triangles of the n-gons.
    ngon_tris = ~small[tri_polygons] if len(tri_polygons) else np.zeros(0, dtype=bool)
    ngon_loops = tri_loops[ngon_tris].ravel()

    corner_loops = np.concatenate([small_loops, ngon_loops]).astype(np.int64)
    face_sizes = np.concatenate([small_total, np.full(int(ngon_tris.sum()), 3, dtype=np.int64)])
    face_polygons = np.concatenate([small_polys, tri_polygons[ngon_tris]]).astype(np.int64)
    return FaceLayout(
        face_sizes=face_sizes.astype(np.uint32),
        face_indices=loop_vertices[corner_loops].astype(np.uint32),
        corner_loops=corner_loops,
        face_polygons=face_polygons,
        loop_count=len(loop_vertices),
    )


def corner_to_loop_values(layout: FaceLayout, corner_values: np.ndarray) -> np.ndarray:
    """Map solver corner values (frames, ΣF, C) to Blender loop values (frames, L, C).

    Loops shared by several solver corners (n-gon fans) get the mean; loops that no solver
    corner touches (cannot happen for a valid layout) stay zero.
    """
    values = np.asarray(corner_values, dtype=np.float32)
    if values.ndim != 3 or values.shape[1] != len(layout.corner_loops):
        raise ValueError(
            f"corner values have shape {values.shape}, expected (frames, {len(layout.corner_loops)}, channels)"
        )
    frames, _, channels = values.shape
    if layout.is_identity:
        return np.ascontiguousarray(values)
    out = np.zeros((frames, layout.loop_count, channels), dtype=np.float64)
    counts = np.bincount(layout.corner_loops, minlength=layout.loop_count)
    if np.all(counts <= 1):
        out[:, layout.corner_loops] = values
        return out.astype(np.float32)
    np.add.at(out, (slice(None), layout.corner_loops), values)
    out /= np.maximum(counts, 1)[None, :, None]
    return out.astype(np.float32)


def face_areas(vertices: np.ndarray, face_sizes: np.ndarray, face_indices: np.ndarray) -> np.ndarray:
    """Area of each triangle or quad face (quads by the half cross product of their diagonals)."""
    v = np.asarray(vertices, dtype=np.float64)
    sizes = np.asarray(face_sizes, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    areas = np.zeros(len(sizes), dtype=np.float64)
    tri = sizes == 3
    if tri.any():
        s = starts[tri]
        a, b, c = v[idx[s]], v[idx[s + 1]], v[idx[s + 2]]
        areas[tri] = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    quad = sizes == 4
    if quad.any():
        s = starts[quad]
        a, b, c, d = v[idx[s]], v[idx[s + 1]], v[idx[s + 2]], v[idx[s + 3]]
        areas[quad] = 0.5 * np.linalg.norm(np.cross(c - a, d - b), axis=1)
    return areas
