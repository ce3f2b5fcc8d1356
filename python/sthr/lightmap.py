"""Lightmaps of a solution: texel conventions, reading EXR frames back, bilinear sampling.

The writing side is :meth:`sthr.Solution.write_lightmaps` (and ``rasterize_lightmap`` for an
in-memory map).  Texel (i, j) of a W×H map has its centre at UV ((i + ½)/W, (j + ½)/H); arrays
are indexed ``[j, i]`` with row 0 at v = 0 (Blender's pixel order).  Files are named
``<object>.<frame:04>.exr`` after the Blender frame number.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._sthr import read_lightmap

__all__ = ["EMPTY", "FOOTPRINT", "GUTTER", "INSIDE", "bilinear", "bilinear_taps", "read_lightmap"]

#: Texel kinds returned by ``Solution.rasterize_lightmap``.
EMPTY, INSIDE, FOOTPRINT, GUTTER = 0, 1, 2, 3


def bilinear_taps(shape: tuple[int, ...], uv: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The four texels (rows j, columns i, weights; each (N, 4)) that bilinear filtering with
    clamped edges (Blender's EXTEND) reads at UV points ``uv`` (N, 2) of a map of ``shape``."""
    h, w = int(shape[0]), int(shape[1])
    p = np.atleast_2d(np.asarray(uv, dtype=np.float64))
    x = p[:, 0] * w - 0.5
    y = p[:, 1] * h - 0.5
    fx, fy = np.floor(x), np.floor(y)
    ax, ay = x - fx, y - fy
    i0 = np.clip(fx, 0, w - 1).astype(np.int64)
    i1 = np.clip(fx + 1, 0, w - 1).astype(np.int64)
    j0 = np.clip(fy, 0, h - 1).astype(np.int64)
    j1 = np.clip(fy + 1, 0, h - 1).astype(np.int64)
    cols = np.stack([i0, i1, i0, i1], axis=1)
    rows = np.stack([j0, j0, j1, j1], axis=1)
    wts = np.stack([(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay], axis=1)
    return rows, cols, wts


def bilinear(image: npt.ArrayLike, uv: npt.ArrayLike) -> np.ndarray:
    """Bilinear samples (N, C) of ``image`` (H, W, C), row 0 at v = 0, at UV points (N, 2)."""
    img = np.asarray(image, dtype=np.float64)
    rows, cols, wts = bilinear_taps(img.shape, uv)
    return np.einsum("nk,nkc->nc", wts, img[rows, cols])
