"""Which side of each surface receives light (no bpy).

A Cycles render shades each side of an opaque surface with the light that reaches that side,
and shows the side the camera looks at.  The solver's ``two_sided`` faces do the same: each face
is two one-sided faces back to back, each lit by what reaches its side (nothing leaks through),
and a corner holds one value: the front's (the normals' side, as a Cycles bake looks along the
normal), or the back's for an object whose front gets almost none of its light (normals pointing
away from the light; the solver names it in ``stats["back_shown"]``).

* ``TWO_SIDED``: every surface receives on both sides.
* ``ONE_SIDED``: only the side the normals point to (what a Cycles *vertex bake* computes);
  an emissive mesh still emits from both sides, as in Cycles.
* ``AUTO`` (the default) gives the same result as ``TWO_SIDED`` at less cost: an **open** mesh
  (a plane, a wall, a room without a ceiling) is two-sided; a **closed** mesh (every edge shared
  by two faces, consistently oriented) has an inside that only light from inside reaches, so it
  is one-sided on the side its light sources are: its normals' side, or the other one
  (``flip_normals``) when every source is there — a room modelled as a scaled default cube,
  normals out, with its lamps inside — and two-sided when sources are on both sides.  A closed
  mesh with no source at all keeps its normals.  A closed mesh with emissive faces counts its own
  emission as a source inside it (Cycles emits from both sides), and any other object outside it
  as a source outside (it sends the outward emission back): a lone glowing sphere is one-sided
  on its inside, a glowing lamp cube in a room two-sided.

Light sources for the side test are point and spot lights, area lights (their centres) and the
emissive faces of other objects (their centres), at the first frame; suns are outside.  Cycles
emits mesh light from both sides of a face whatever the material's emission sampling (measured
headless: a Cycles bake above and below a downward-facing emitter), which the two-sided meshes
follow; Blender's area lights are one-sided.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["SIDE_MODES", "Closure", "closure", "points_inside", "choose_sides"]

#: The surface-side modes: (identifier, label, description).
SIDE_MODES: tuple[tuple[str, str, str], ...] = (
    (
        "AUTO",
        "Automatic",
        "Both sides of every surface receive the light that reaches them, as in a Cycles render "
        "(closed meshes only on the side their lights are, which gives the same at less cost)",
    ),
    (
        "TWO_SIDED",
        "Two-Sided",
        "Both sides of every surface receive the light that reaches them, closed meshes too",
    ),
    (
        "ONE_SIDED",
        "One-Sided",
        "Only the side the normals point to receives light, as in a Cycles vertex bake",
    ),
)


class Closure:
    """How a mesh's faces close up: ``closed`` (every edge shared by exactly two faces),
    ``consistent`` (each shared edge is used once in each direction), and ``outward`` (the
    signed volume is positive: normals point out) when both hold."""

    def __init__(self, closed: bool, consistent: bool, outward: bool) -> None:
        self.closed = closed
        self.consistent = consistent
        self.outward = outward

    @property
    def oriented_closed(self) -> bool:
        """A closed, consistently oriented surface: it has an inside and an outside."""
        return self.closed and self.consistent


def _triangles(face_sizes: np.ndarray, face_indices: np.ndarray) -> np.ndarray:
    """(T, 3) vertex indices of the fan triangles of every face (one per triangle, two per quad)."""
    sizes = np.asarray(face_sizes, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    first = np.stack([idx[starts], idx[starts + 1], idx[starts + 2]], axis=1)
    q = starts[sizes == 4]
    second = np.stack([idx[q], idx[q + 2], idx[q + 3]], axis=1)
    return np.concatenate([first, second]).reshape(-1, 3)


def _welded(vertices: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``idx`` with each vertex replaced by the first vertex at the same position (positions
    rounded to 1e-7 of the mesh's bounding-box diagonal)."""
    v = vertices.reshape(-1, 3)
    if len(v) == 0:
        return idx
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if not np.isfinite(size) or size <= 0.0:
        return idx
    keys = np.round((v - v.min(axis=0)) / (1e-7 * size)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)][idx]


def closure(vertices: np.ndarray, face_sizes: np.ndarray, face_indices: np.ndarray) -> Closure:
    """Whether the mesh is closed and consistently oriented, and if so whether outward.

    Coincident vertices are welded first (within 1e-7 of the mesh's size): a box modelled as
    six separate grids, as imported meshes often are, is closed where its sides meet, and
    treated as open it was made two-sided, and its inner sides received the light that leaks
    under it (the lit room's box 1.58× Cycles)."""
    sizes = np.asarray(face_sizes, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    if len(sizes) == 0:
        return Closure(False, False, False)
    idx = _welded(np.asarray(vertices, dtype=np.float64), idx)
    starts = np.cumsum(sizes) - sizes
    offsets = np.arange(len(idx)) - np.repeat(starts, sizes)
    nxt = np.repeat(starts, sizes) + (offsets + 1) % np.repeat(sizes, sizes)
    a, b = idx, idx[nxt]
    und = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)
    _, inverse, counts = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    closed = bool((counts == 2).all())
    if not closed:
        return Closure(False, False, False)
    directed = np.unique(np.stack([a, b], axis=1), axis=0)
    consistent = len(directed) == len(a)  # no directed edge used twice
    if not consistent:
        return Closure(True, False, False)
    v = np.asarray(vertices, dtype=np.float64)
    t = _triangles(sizes, idx)
    p0, p1, p2 = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    volume = float(np.einsum("ij,ij->i", p0, np.cross(p1, p2)).sum()) / 6.0
    return Closure(True, True, volume > 0.0)


def points_inside(
    world_vertices: np.ndarray, face_sizes: np.ndarray, face_indices: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """For each point, whether it lies inside the closed mesh (ray parity along a fixed,
    generic direction; points on the surface count as either)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    v = np.asarray(world_vertices, dtype=np.float64)
    # A point outside the mesh's bounding box is outside it (most lights, for small objects and
    # instances): only the others are ray-tested.
    near = ((pts >= v.min(axis=0)) & (pts <= v.max(axis=0))).all(axis=1)
    if not near.all():
        inside = np.zeros(len(pts), dtype=bool)
        if near.any():
            inside[near] = points_inside(v, face_sizes, face_indices, pts[near])
        return inside
    t = _triangles(face_sizes, face_indices)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    d = np.array([0.5773502691896258, 0.6123724356957945, 0.5400617248673217])  # generic
    e1, e2 = b - a, c - a
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    inside = np.zeros(len(pts), dtype=bool)
    for i, o in enumerate(pts):
        s = o - a
        u = np.einsum("ij,ij->i", s, pvec) * inv
        q = np.cross(s, e1)
        w = (q @ d) * inv
        dist = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= 0.0) & (w >= 0.0) & (u + w <= 1.0) & (dist > 0.0)
        inside[i] = bool(hit.sum() % 2)
    return inside


def choose_sides(meshes: Sequence, light_points: np.ndarray, mode: str, suns: bool = False) -> list[str]:
    """Set ``two_sided`` and ``flip_normals`` on each exported mesh (``ExportedMesh``) for
    ``mode``; ``light_points`` (K, 3) are the world positions of the point, spot and area lights
    at the first frame, ``suns`` whether a sun lights the scene.  Returns notes (one per object
    whose normals were flipped)."""
    if mode not in {m[0] for m in SIDE_MODES}:
        raise ValueError(f"unknown surface mode {mode!r}")
    notes: list[str] = []
    lights = np.asarray(light_points, dtype=np.float64).reshape(-1, 3)
    emitters = {m.name: _emitter_points(m) for m in meshes}
    emitters = {name: p for name, p in emitters.items() if len(p)}  # few: keeps the loop below linear
    closures: dict[tuple[int, int, int], Closure] = {}  # instances share their arrays
    for m in meshes:
        emissive = bool((np.asarray(m.emission) > 0.0).any())
        if getattr(m, "is_light", False):
            m.two_sided, m.flip_normals = False, False  # Blender's area lights are one-sided
            continue
        if mode == "ONE_SIDED":
            # Reception on the normals' side only; an emissive mesh still emits from both
            # sides, as Cycles does.
            m.two_sided, m.flip_normals = emissive, False
            continue
        if mode == "TWO_SIDED":
            m.two_sided, m.flip_normals = True, False
            continue
        key = (id(m.vertices), id(m.face_sizes), id(m.face_indices))
        shape = closures.get(key)
        if shape is None:
            shape = closures[key] = closure(m.vertices, m.face_sizes, m.face_indices)
        if not shape.oriented_closed:
            m.two_sided, m.flip_normals = True, False
            continue
        m.two_sided = False
        m.flip_normals = False
        sources = [lights] + [p for name, p in emitters.items() if name != m.name]
        if emissive:
            # Its own emission lights its inside (Cycles emits from both sides); what it emits
            # outwards comes back to its outside from any other object there.
            sources += [_box_corners(o) for o in meshes if o is not m and not getattr(o, "is_light", False)]
        points = np.concatenate(sources) if sources else np.zeros((0, 3))
        if len(points) == 0 and not suns and not emissive:
            continue
        world = _world_vertices(m)
        inside = points_inside(world, m.face_sizes, m.face_indices, points)
        # Suns shine from outside.
        any_in, any_out = bool(inside.any()) or emissive, bool((~inside).any()) or suns
        front_is_inside = not shape.outward
        if any_in and any_out:
            m.two_sided = True
        elif (any_in and not front_is_inside) or (any_out and front_is_inside):
            m.flip_normals = True  # every source is behind the normals
            where = "inside" if any_in else "outside"
            notes.append(
                f"object '{m.name}' is closed with its normals pointing {'in' if front_is_inside else 'out'}"
                f" and every light {where} it: it receives light on its {where}"
            )
    return notes


def _corners(points: np.ndarray) -> np.ndarray:
    """The 8 corners of the axis-aligned box of ``points`` (none for no points)."""
    if len(points) == 0:
        return np.zeros((0, 3))
    lo, hi = points.min(axis=0), points.max(axis=0)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _box_corners(m) -> np.ndarray:
    """The 8 corners of an object's world bounding box at the first frame."""
    return _corners(_world_vertices(m))


def _world_vertices(m) -> np.ndarray:
    v = np.asarray(m.vertices, dtype=np.float64)
    w = np.asarray(m.world_from_object, dtype=np.float64)
    mat = w[0] if w.ndim == 3 else w
    return v @ mat[:3, :3].T + mat[:3, 3]


def _emitter_points(m, limit: int = 64) -> np.ndarray:
    """World centres of an object's emissive faces at the first frame (at most ``limit``)."""
    emission = np.asarray(m.emission)
    faces = np.flatnonzero((emission > 0.0).any(axis=1)) if emission.ndim == 2 else np.zeros(0, int)
    if len(faces) == 0:
        return np.zeros((0, 3))
    if len(faces) > limit:
        faces = faces[np.linspace(0, len(faces) - 1, limit).astype(int)]
    sizes = np.asarray(m.face_sizes, dtype=np.int64)
    idx = np.asarray(m.face_indices, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    world = _world_vertices(m)
    return np.array([world[idx[starts[f] : starts[f] + sizes[f]]].mean(axis=0) for f in faces])


def enclosing_mesh(meshes: Sequence) -> str | None:
    """The name of a closed mesh that receives light only on its inside and holds every other
    mesh (every corner of their world bounding boxes, at every frame), or ``None``.

    Light from infinity (the World) cannot reach any receiving side of such a scene, so it need
    not be solved (run after :func:`choose_sides`)."""
    for m in meshes:
        if getattr(m, "is_light", False) or m.two_sided:
            continue
        shape = closure(m.vertices, m.face_sizes, m.face_indices)
        if not shape.oriented_closed:
            continue
        receives_inside = shape.outward == bool(m.flip_normals)
        if not receives_inside:
            continue
        w = np.asarray(m.world_from_object, dtype=np.float64)
        if w.ndim == 3 and len(w) > 1 and not np.allclose(w, w[0]):
            continue  # a moving room: not worth the test
        points = [_box_corners_over_frames(o) for o in meshes if o is not m]
        pts = np.concatenate(points) if points else np.zeros((0, 3))
        if len(pts) == 0 or points_inside(_world_vertices(m), m.face_sizes, m.face_indices, pts).all():
            return m.name
    return None


def _box_corners_over_frames(m) -> np.ndarray:
    """The corners of an object's world bounding box at every frame."""
    corners = _corners(np.asarray(m.vertices, dtype=np.float64))
    if len(corners) == 0:
        return corners
    w = np.asarray(m.world_from_object, dtype=np.float64).reshape(-1, 4, 4)
    return np.einsum("fij,cj->fci", w[:, :3, :3], corners).reshape(-1, 3) + np.repeat(w[:, :3, 3], 8, axis=0)
