"""Lightmap settings and file layout (no bpy).

Files: ``<bake folder>/<safe object name>.<frame:04>.exr`` (the name the solver writes, see
``sthr::lightmap::file_name``); the bake folder is a Blender path, relative (``//``) to the
.blend by default.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass

import numpy as np

from .mesh import FaceLayout

__all__ = ["LightmapSettings", "corner_uvs", "file_for_frame", "safe_name", "header_for"]

_SAFE = re.compile(r"[^A-Za-z0-9_.\-]")
_MAX_STEM = 120


def safe_name(name: str) -> str:
    """The file-name stem the solver uses for an object (mirrors ``sthr::output::safe_name``)."""
    s = _SAFE.sub("_", name).lstrip(".")
    return (s or "_")[:_MAX_STEM]


def file_for_frame(object_name: str, frame: int) -> str:
    """File name of ``object_name``'s lightmap at Blender frame ``frame``."""
    return f"{safe_name(object_name)}.{frame:04d}.exr"


@dataclass(frozen=True)
class LightmapSettings:
    """What the lightmap part of a bake needs from the panel.

    Attributes:
        uv_map: name of the lightmap UV map (used if present, else created by lightmap pack).
        texel_density: texels per metre of surface.
        min_resolution, max_resolution: bounds on the square map side.
        margin: gutter rings dilated around the covered texels.
        folder: Blender path of the bake folder (``//`` = beside the .blend).
    """

    uv_map: str = "sthr_lightmap"
    texel_density: float = 32.0
    min_resolution: int = 16
    max_resolution: int = 1024
    margin: int = 2
    folder: str = "//sthr_bake"

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad value."""
        if not self.uv_map.strip():
            raise ValueError("the lightmap UV map needs a name")
        if not (self.texel_density > 0.0 and math.isfinite(self.texel_density)):
            raise ValueError(f"texel density {self.texel_density} must be positive")
        if not (1 <= self.min_resolution <= self.max_resolution <= 16384):
            raise ValueError(f"lightmap resolution range {self.min_resolution}–{self.max_resolution} is invalid")
        if not (0 <= self.margin <= 64):
            raise ValueError(f"lightmap margin {self.margin} must be in 0–64")
        if not self.folder.strip():
            raise ValueError("the bake folder needs a path")


def corner_uvs(layout: FaceLayout, loop_uvs: np.ndarray) -> np.ndarray:
    """Per solver corner UVs (ΣF, 2) from per-loop UVs (L, 2)."""
    uv = np.asarray(loop_uvs, dtype=np.float64).reshape(-1, 2)
    if len(uv) != layout.loop_count:
        raise ValueError(f"{len(uv)} loop UVs for a mesh of {layout.loop_count} loops")
    return np.ascontiguousarray(uv[layout.corner_loops])


def header_for(solver_settings: dict, lightmap: LightmapSettings, frame_start: int, frame_count: int) -> dict[str, str]:
    """EXR header text attributes (written as ``sthr:<key>``)."""
    return {
        "settings": json.dumps(solver_settings, sort_keys=True),
        "lightmap": json.dumps(asdict(lightmap), sort_keys=True),
        "frameRange": f"{frame_start}-{frame_start + frame_count - 1}",
    }
