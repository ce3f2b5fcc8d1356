"""Blender light units → the solver's radiometric units.

The solver works in radiance (W·sr⁻¹·m⁻²).  Blender's conventions, measured against Cycles'
DIFFUSE bake (notes/blender.md §4.1):

* point light of power P: radiant intensity I = P / (4π) W/sr;
* spot light: the same intensity as a point light of equal power (no cone renormalisation);
* sun light of strength S: irradiance E = S W/m² on a surface facing it;
* area light of power P and area A (object scale included), ``normalize=True``: one-sided
  emitted radiance Lₑ = P / (π·A); with ``normalize=False``: Lₑ = P / π;
* emission shader: Lₑ = colour × strength;
* every light is multiplied per channel by its colour, by 2^exposure, and by its blackbody
  colour when ``use_temperature`` is on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "area_light_area",
    "area_light_radiance",
    "light_tint",
    "point_intensity",
    "sun_irradiance",
]


def light_tint(
    color: Sequence[float],
    exposure: float = 0.0,
    temperature_color: Sequence[float] | None = None,
) -> np.ndarray:
    """Per-channel multiplier of a light: colour × 2^exposure (× blackbody colour)."""
    tint = np.asarray(color, dtype=np.float64)[:3] * (2.0 ** float(exposure))
    if temperature_color is not None:
        tint = tint * np.asarray(temperature_color, dtype=np.float64)[:3]
    return tint


def point_intensity(power_w: float) -> float:
    """Radiant intensity (W/sr) of a point or spot light of power ``power_w`` watts."""
    return float(power_w) / (4.0 * math.pi)


def sun_irradiance(strength: float) -> float:
    """Irradiance (W/m²) of a sun light of strength ``strength``."""
    return float(strength)


def area_light_area(shape: str, size: float, size_y: float, scale_x: float = 1.0, scale_y: float = 1.0) -> float:
    """World-space area (m²) of an area light of the given shape, object scale included."""
    sx, sy = abs(float(scale_x)), abs(float(scale_y))
    if shape == "SQUARE":
        return size * size * sx * sy
    if shape == "RECTANGLE":
        return size * size_y * sx * sy
    if shape == "DISK":
        return math.pi * (0.5 * size) ** 2 * sx * sy
    if shape == "ELLIPSE":
        return math.pi * (0.5 * size) * (0.5 * size_y) * sx * sy
    raise ValueError(f"unknown area light shape {shape!r}")


def area_light_radiance(power_w: float, area: float, normalize: bool = True) -> float:
    """One-sided emitted radiance (W·sr⁻¹·m⁻²) of an area light.

    With ``normalize`` (Blender's default) the power is spread over the area: Lₑ = P/(π·A);
    without it, Lₑ = P/π whatever the size.
    """
    if not normalize:
        return float(power_w) / math.pi
    if area <= 0.0:
        return 0.0
    return float(power_w) / (math.pi * area)
