"""The exported scene: plain arrays handed to the solver, and the solver scene built from them.

``blender/export.py`` fills an :class:`ExportedScene` on the main thread; everything after that
(validation, building ``sthr.Scene``, mapping the solution back to loops) needs no bpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from .mesh import FaceLayout, face_areas

__all__ = [
    "ExportError",
    "ExportedLight",
    "ExportedMesh",
    "ExportedScene",
    "build_solver_scene",
]


class ExportError(Exception):
    """The Blender scene cannot be baked; the message names the object at fault."""


@dataclass
class ExportedMesh:
    """One solver object: a Blender mesh object, an area light turned into an emitter, or
    geometry that lights and shadows the bake without receiving it (``occluder_only``: a curve,
    text, surface or metaball object, or an instance).

    Attributes:
        name: Blender object name (errors and results are keyed by it).
        vertices: (V, 3) float64 object-space positions.
        layout: solver faces and their loop map (``None`` for area-light emitters).
        reflectance: (F, 3) diffuse reflectance per solver face, in [0, 0.999]: what carries
            light between surfaces.
        shown_reflectance: (F, 3) the reflectance the bake shows, where it differs from
            ``reflectance`` (a Principled BSDF's diffuse colour under its specular layer), or
            ``None``; 0 wherever ``reflectance`` is.
        emission: (F, 3) emitted radiance per solver face.
        world_from_object: (N, 4, 4) row-major transform per frame.
        emission_scale: (N,) per-frame factor on ``emission``, or ``None``.
        two_sided: faces receive and emit on both sides (``core.sides``).
        flip_normals: one-sided faces receive on the back of their normals (``core.sides``).
        is_light: True for an area light's emitter (no bake-back).
        occluder_only: True for geometry that occludes and reflects but cannot hold a bake
            (no bake-back, no lightmap); its faces are still solved.
        occludes: False for an emitter that blocks no light (an area light: in Cycles it is not
            geometry, and light passes behind it).
    """

    name: str
    vertices: np.ndarray
    face_sizes: np.ndarray
    face_indices: np.ndarray
    reflectance: np.ndarray
    emission: np.ndarray
    world_from_object: np.ndarray
    layout: FaceLayout | None = None
    emission_scale: np.ndarray | None = None
    shown_reflectance: np.ndarray | None = None
    two_sided: bool = False
    flip_normals: bool = False
    is_light: bool = False
    occluder_only: bool = False
    occludes: bool = True

    @property
    def baked(self) -> bool:
        """True if the solution is written back to this object (a Blender mesh object)."""
        return not (self.is_light or self.occluder_only)


@dataclass
class ExportedLight:
    """A point, spot, sun or world light, sampled per frame.

    ``kind`` is ``POINT``, ``SPOT``, ``SUN`` or ``WORLD`` (the world's background: a uniform
    sky at infinity).  ``position`` (N, 3) world space (unused for suns and the world),
    ``direction`` (N, 3) unit vector the light points along (Blender's local −Z; unused for
    points and the world), ``color`` (N, 3) per-channel tint, ``intensity`` (N,) W/sr for
    point/spot, W/m² for sun; for the world ``color`` × ``intensity`` is the sky's radiance
    (W·sr⁻¹·m⁻², the Background node's Color × Strength).
    """

    name: str
    kind: str
    position: np.ndarray
    direction: np.ndarray
    color: np.ndarray
    intensity: np.ndarray
    cone_angle: float = 0.0
    blend: float = 0.0
    #: Sphere radius (m) of a point or spot light: soft shadows.
    radius: float = 0.0


@dataclass
class ExportedScene:
    """Everything the solver needs, as arrays."""

    frame_start: int
    frame_count: int
    fps: float
    meshes: list[ExportedMesh] = field(default_factory=list)
    lights: list[ExportedLight] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def validate(self) -> None:
        """Check what the add-on can check cheaply, naming the object at fault.

        The solver validates everything again; this catches the common mistakes (non-finite
        values, meshes without area, nothing to bake) with a message about the Blender object.
        """
        if not any(m.baked for m in self.meshes):
            raise ExportError("no mesh object takes part in the bake")
        n = self.frame_count
        areas_of: dict[tuple[int, int, int], np.ndarray] = {}  # instances share their arrays
        for m in self.meshes:
            kind = "area light" if m.is_light else "object"
            if m.world_from_object.shape != (n, 4, 4):
                raise ExportError(f"{kind} '{m.name}': expected {n} transforms, got {m.world_from_object.shape}")
            bad = ~np.isfinite(m.world_from_object).all(axis=(1, 2))
            if bad.any():
                frame = self.frame_start + int(np.flatnonzero(bad)[0])
                raise ExportError(f"{kind} '{m.name}' has a non-finite transform at frame {frame}")
            if not np.isfinite(m.vertices).all():
                raise ExportError(f"{kind} '{m.name}' has non-finite vertex positions")
            if len(m.face_sizes) == 0:
                raise ExportError(f"{kind} '{m.name}' has no faces")
            key = (id(m.vertices), id(m.face_sizes), id(m.face_indices))
            areas = areas_of.get(key)
            if areas is None:
                areas = areas_of[key] = face_areas(m.vertices, m.face_sizes, m.face_indices)
            if not (areas > 0.0).any():
                raise ExportError(f"{kind} '{m.name}' has zero area (all its faces are degenerate)")
            if not (np.isfinite(m.emission).all() and (m.emission >= 0.0).all()):
                raise ExportError(f"{kind} '{m.name}' has negative or non-finite emission")
        for light in self.lights:
            # A point light has no direction, a sun no position, the world neither: those are
            # not checked.
            arrays = {"color": light.color, "power": light.intensity}
            if light.kind in {"POINT", "SPOT"}:
                arrays["position"] = light.position
            if light.kind in {"SPOT", "SUN"}:
                arrays["direction"] = light.direction
            for what, arr in arrays.items():
                bad = ~np.isfinite(np.asarray(arr, dtype=np.float64).reshape(n, -1)).all(axis=1)
                if bad.any():
                    frame = self.frame_start + int(np.flatnonzero(bad)[0])
                    raise ExportError(f"light '{light.name}' has a non-finite {what} at frame {frame}")


def build_solver_scene(exported: ExportedScene, sthr: ModuleType) -> tuple[Any, dict[str, int]]:
    """Build an ``sthr.Scene`` from ``exported``.

    Returns the scene and the solver object index of each baked mesh by name (not of area
    lights, nor of occluder-only geometry: those receive no bake-back).
    ``sthr`` is passed in so that this module stays importable without the native module.
    """
    scene = sthr.Scene(frame_start=exported.frame_start, frame_count=exported.frame_count, fps=exported.fps)
    indices: dict[str, int] = {}
    for m in exported.meshes:
        index = scene.add_object(
            m.name,
            np.ascontiguousarray(m.vertices, dtype=np.float64),
            np.ascontiguousarray(m.face_sizes, dtype=np.uint32),
            np.ascontiguousarray(m.face_indices, dtype=np.uint32),
            np.ascontiguousarray(m.reflectance, dtype=np.float64),
            np.ascontiguousarray(m.emission, dtype=np.float64),
            np.ascontiguousarray(m.world_from_object, dtype=np.float64),
            emission_scale=None
            if m.emission_scale is None
            else np.ascontiguousarray(m.emission_scale, dtype=np.float64),
            two_sided=m.two_sided,
            flip_normals=m.flip_normals,
            shown_reflectance=None
            if m.shown_reflectance is None
            else np.ascontiguousarray(m.shown_reflectance, dtype=np.float64),
            occludes=m.occludes,
        )
        if m.baked:
            indices[m.name] = int(index)
    for light in exported.lights:
        pos = np.ascontiguousarray(light.position, dtype=np.float64)
        direction = np.ascontiguousarray(light.direction, dtype=np.float64)
        color = np.ascontiguousarray(light.color, dtype=np.float64)
        intensity = np.ascontiguousarray(light.intensity, dtype=np.float64)
        if light.kind == "POINT":
            scene.add_point_light(light.name, pos, color, intensity, radius=light.radius)
        elif light.kind == "SPOT":
            scene.add_spot_light(
                light.name, pos, direction, color, intensity, light.cone_angle, light.blend, radius=light.radius
            )
        elif light.kind == "SUN":
            scene.add_sun_light(light.name, direction, color, intensity)
        elif light.kind == "WORLD":
            scene.add_environment_light(light.name, color, intensity)
        else:
            raise ExportError(f"light '{light.name}': unsupported kind {light.kind}")
    return scene, indices
