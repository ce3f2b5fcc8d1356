"""Bake settings: quality presets and their mapping to ``sthr.Settings`` keyword arguments."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BASIS_ORDERS", "QUALITY_PRESETS", "BakeSettings", "threshold_for"]

#: Time basis choices shown in the panel: (identifier, label, description, order L).
BASIS_ORDERS: tuple[tuple[str, str, str, int], ...] = (
    ("HAAR", "Haar", "Piecewise-constant time basis (L = 1)", 1),
    ("M2", "M2", "Piecewise-linear multiwavelets (L = 2), the paper's default", 2),
    ("M3", "M3", "Piecewise-quadratic multiwavelets (L = 3)", 3),
)

#: Refinement threshold ε of each quality preset (relative to the scene's radiance scale).
QUALITY_PRESETS: dict[str, float] = {
    "PREVIEW": 0.2,
    "DEFAULT": 0.05,
    "PRODUCTION": 0.01,
}


def threshold_for(quality: str, custom_threshold: float) -> float:
    """Threshold ε for a preset identifier; ``CUSTOM`` uses ``custom_threshold``."""
    if quality == "CUSTOM":
        return float(custom_threshold)
    try:
        return QUALITY_PRESETS[quality]
    except KeyError:
        raise ValueError(f"unknown quality preset {quality!r}") from None


def order_for(basis: str) -> int:
    """Time basis order L for a basis identifier (``HAAR``, ``M2``, ``M3``)."""
    for ident, _label, _desc, order in BASIS_ORDERS:
        if ident == basis:
            return order
    raise ValueError(f"unknown time basis {basis!r}")


@dataclass(frozen=True)
class BakeSettings:
    """Everything the bake needs from the panel, as plain values.

    Attributes:
        frame_start: first frame baked (frame index 0 of the solution).
        frame_end: last frame baked, inclusive.
        fps: frames per second of the scene (``render.fps / render.fps_base``).
        order: time basis order L (1, 2 or 3).
        threshold: refinement threshold ε.
        smoothing_angle: reconstruction smoothing angle, radians.
        threads: solver threads, 0 = all cores.
        final_gather: read each vertex colour by final gather at the corner (sharp shadow and
            spot-cone edges inside large faces; slower, keeps the links while baking back), with
            the nearby leaves read with their shapes (``sthr.Settings.leaf_shapes``: a room's
            corners and contact edges).
        collection: name of the collection whose meshes take part, or ``None`` for every
            visible mesh object of the scene ("" = the Collection choice with none chosen, an
            error).
        surfaces: which sides of the surfaces receive light (``core.sides.SIDE_MODES``).
    """

    frame_start: int
    frame_end: int
    fps: float
    order: int = 2
    threshold: float = 0.05
    smoothing_angle: float = math.radians(30.0)
    threads: int = 0
    final_gather: bool = True
    collection: str | None = None
    surfaces: str = "AUTO"

    @property
    def frame_count(self) -> int:
        """Number of frames baked (at least one for a valid range)."""
        return self.frame_end - self.frame_start + 1

    def validate(self) -> None:
        """Raise ``ValueError`` with a readable message if a value is out of range."""
        if self.frame_end < self.frame_start:
            raise ValueError(f"frame range {self.frame_start}–{self.frame_end} contains no frame")
        if not (self.fps > 0.0 and math.isfinite(self.fps)):
            raise ValueError(f"frame rate {self.fps} must be positive")
        if self.order not in (1, 2, 3):
            raise ValueError(f"time basis order {self.order} must be 1, 2 or 3")
        if not (self.threshold > 0.0 and math.isfinite(self.threshold)):
            raise ValueError(f"threshold {self.threshold} must be positive")
        if not (0.0 <= self.smoothing_angle <= math.pi):
            raise ValueError(f"smoothing angle {self.smoothing_angle} rad must be in [0, π]")
        if self.threads < 0:
            raise ValueError(f"thread count {self.threads} must be ≥ 0")
        if self.collection is not None and not self.collection.strip():
            raise ValueError("Objects is set to Collection, but no collection is chosen")
        from .sides import SIDE_MODES

        if self.surfaces not in {m[0] for m in SIDE_MODES}:
            raise ValueError(f"unknown surface mode {self.surfaces!r}")

    def solver_kwargs(self) -> dict[str, object]:
        """Keyword arguments for ``sthr.Settings``."""
        return {
            "order": self.order,
            "threshold": self.threshold,
            "threads": self.threads,
            "smoothing_angle": self.smoothing_angle,
            "final_gather": self.final_gather,
            "leaf_shapes": self.final_gather,
            "method": "space_time",
        }
