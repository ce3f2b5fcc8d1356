"""Blender lights in the solver's units (no writes to Blender data): colour with exposure and
temperature, spot and sun directions per frame, area lights as one-sided emissive polygons,
and what of a light the solver does not follow.  Used by :mod:`.export`.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from ..core import units
from ..core.scene import ExportedMesh, ExportError
from . import compat

__all__ = ["area_light_emitter", "light_colour", "light_detail_warnings", "light_direction"]

#: Segments of the polygon that stands in for a disk or ellipse area light.
DISK_SEGMENTS = 32


def light_colour(light: bpy.types.Light) -> np.ndarray:
    return units.light_tint(light.color[:3], compat.light_exposure(light), compat.light_temperature_color(light))


def _area_light_geometry(light: bpy.types.AreaLight) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local-space emitter polygon of an area light, facing −Z (Blender's emission side)."""
    sx = 0.5 * light.size
    sy = 0.5 * (light.size_y if light.shape in {"RECTANGLE", "ELLIPSE"} else light.size)
    if light.shape in {"SQUARE", "RECTANGLE"}:
        verts = np.array([[-sx, -sy, 0.0], [sx, -sy, 0.0], [sx, sy, 0.0], [-sx, sy, 0.0]])
        # Clockwise seen from +Z, so that the face normal is −Z.
        return verts, np.array([4], np.uint32), np.array([0, 3, 2, 1], np.uint32)
    a = np.linspace(0.0, 2.0 * math.pi, DISK_SEGMENTS, endpoint=False)
    ring = np.stack([sx * np.cos(a), sy * np.sin(a), np.zeros_like(a)], axis=1)
    verts = np.vstack([np.zeros((1, 3)), ring])
    i = np.arange(DISK_SEGMENTS)
    tris = np.stack([np.zeros_like(i), (i + 1) % DISK_SEGMENTS + 1, i + 1], axis=1)
    return verts, np.full(DISK_SEGMENTS, 3, np.uint32), tris.ravel().astype(np.uint32)


def light_detail_warnings(lob: bpy.types.Object) -> list[str]:
    """What of a light the solver does not follow (spot blend, size and shape of area lights,
    disks and ellipses are followed)."""
    light = lob.data
    out = []
    if light.type in {"POINT", "SPOT"} and light.shadow_soft_size > 0.0 and getattr(light, "use_soft_falloff", False):
        out.append(
            f"light '{lob.name}': its soft falloff is not followed: the bake treats it as a uniformly emitting "
            f"sphere of radius {light.shadow_soft_size:g} m (soft shadows followed; the two differ only close to it)"
        )
    if light.type == "SUN" and light.angle > 0.0:
        out.append(
            f"sun '{lob.name}': angle {math.degrees(light.angle):.3g}° is ignored: treated as parallel light "
            "(hard shadows)"
        )
    if light.type == "AREA" and getattr(light, "spread", math.pi) < math.pi - 1e-6:
        out.append(
            f"area light '{lob.name}': spread {math.degrees(light.spread):.3g}° is ignored: it emits over the "
            "whole hemisphere (spread 180°)"
        )
    if not compat.light_casts_shadow(light):
        out.append(f"light '{lob.name}' casts no shadows in Blender (Cast Shadow off), but is shadowed in the bake")
    if compat.light_linked(lob):
        out.append(
            f"light '{lob.name}': light and shadow linking are ignored: it lights and is blocked by everything"
        )
    return out


def light_direction(name: str, world: np.ndarray, frame_start: int) -> np.ndarray:
    """(N, 3) unit direction a spot or sun light points along: its local −Z axis.  Scaled to
    zero along Z, the axis is taken from X × Y (the orientation is still defined); scaled to
    zero along two axes it is not, and that frame is refused."""
    axis = -world[:, :3, 2]
    norm = np.linalg.norm(axis, axis=1)
    flat = ~(norm > 0.0)
    if flat.any():
        alt = -np.cross(world[:, :3, 0], world[:, :3, 1])
        axis = np.where(flat[:, None], alt, axis)
        norm = np.linalg.norm(axis, axis=1)
    bad = ~(norm > 0.0) | ~np.isfinite(norm)
    if bad.any():
        frame = frame_start + int(np.flatnonzero(bad)[0])
        raise ExportError(f"light '{name}' is scaled to zero at frame {frame}: the direction it points to is undefined")
    return axis / norm[:, None]


def area_light_emitter(lob: bpy.types.Object, world: np.ndarray, power: np.ndarray, tint: np.ndarray) -> ExportedMesh:
    """An area light as a one-sided emissive polygon with radiance P/(π·A) (notes §4.1)."""
    light = lob.data
    verts, sizes, idx = _area_light_geometry(light)
    scale_x = np.linalg.norm(world[:, :3, 0], axis=1)
    scale_y = np.linalg.norm(world[:, :3, 1], axis=1)
    area = np.array(
        [units.area_light_area(light.shape, light.size, light.size_y, sx, sy) for sx, sy in zip(scale_x, scale_y)]
    )
    normalized = compat.area_light_normalized(light)
    radiance = np.array([units.area_light_radiance(p, a, normalized) for p, a in zip(power, area)])
    rgb = tint * radiance[:, None]  # (N, 3) per frame
    lum = rgb.sum(axis=1)
    ref = int(np.argmax(lum))
    emission = rgb[ref]
    scale = None
    if not np.allclose(lum, lum[ref]):
        scale = lum / lum[ref] if lum[ref] > 0 else np.zeros_like(lum)
    nf = len(sizes)
    return ExportedMesh(
        name=lob.name,
        vertices=verts,
        face_sizes=sizes,
        face_indices=idx,
        reflectance=np.zeros((nf, 3)),
        emission=np.tile(emission, (nf, 1)),
        world_from_object=np.ascontiguousarray(world),
        emission_scale=scale,
        is_light=True,
        occludes=False,  # Cycles' area lights are not geometry: light passes behind them
    )

