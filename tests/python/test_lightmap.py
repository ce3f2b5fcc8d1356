"""Lightmaps through the Python module: EXR sequences, texel kinds, errors, USD helpers."""

from __future__ import annotations

import os

import numpy as np
import pytest
import scenes

import sthr
import sthr.lightmap as lm

HALF_REL = 2.0**-11  # half-float rounding, normal range


def atlas_uvs(rects):
    """Per-corner UVs of quads mapped to rectangles (x0, y0, x1, y1), corners (0,0),(1,0),(1,1),(0,1)."""
    out = []
    for x0, y0, x1, y1 in rects:
        out += [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return np.array(out)


RECTS = [(0.05 + 0.32 * (f % 3), 0.05 + 0.5 * (f // 3), 0.3 + 0.32 * (f % 3), 0.42 + 0.5 * (f // 3)) for f in range(6)]


@pytest.fixture(scope="module")
def furnace():
    # Exact answer everywhere: L = Le / (1 − ρ) = 2.
    return sthr.solve(scenes.closed_box_scene(frames=3, emission=1.0, rho=0.5), sthr.Settings.preview())


def test_sequence_files_values_and_header(furnace, tmp_path):
    uvs = atlas_uvs(RECTS)
    info = furnace.write_lightmaps(0, uvs, tmp_path / "bake", resolution=(40, 30), header={"settings": '{"a": 1}'})
    names = [os.path.basename(f) for f in info["files"]]
    assert names == ["Box.0001.exr", "Box.0002.exr", "Box.0003.exr"]
    assert sorted(os.listdir(tmp_path / "bake")) == names  # nothing temporary left
    assert (info["width"], info["height"]) == (40, 30)
    for k, path in enumerate(info["files"]):
        rgb, header = lm.read_lightmap(path)
        assert rgb.shape == (30, 40, 3)
        assert header["sthr:frame"] == str(k + 1) and header["sthr:settings"] == '{"a": 1}'
        direct, kind = furnace.rasterize_lightmap(0, uvs, 40, 30, k)
        np.testing.assert_allclose(rgb, direct, rtol=HALF_REL, atol=0)
        covered = kind != lm.EMPTY
        # Every covered texel (inside, footprint and gutter alike) carries the furnace value;
        # 1e-3 is the solver's own furnace tolerance (tests/python/test_solve.py).
        np.testing.assert_allclose(rgb[covered], 2.0, rtol=1e-3 + HALF_REL)
        assert (rgb[~covered] == 0).all()
        # Texel centres inside face f hold radiance_at at the centre's position in the rectangle.
        h, w = kind.shape
        for j, i in zip(*np.nonzero(kind == lm.INSIDE)):
            c = ((i + 0.5) / w, (j + 0.5) / h)
            f = next(n for n, r in enumerate(RECTS) if r[0] <= c[0] <= r[2] and r[1] <= c[1] <= r[3])
            x0, y0, x1, y1 = RECTS[f]
            want = furnace.radiance_at(0, f, (c[0] - x0) / (x1 - x0), (c[1] - y0) / (y1 - y0), k)
            np.testing.assert_allclose(rgb[j, i], want, rtol=HALF_REL)


def test_texel_kinds_and_density(furnace):
    uvs = atlas_uvs(RECTS)
    n = furnace.lightmap_resolution(0, uvs, 20.0)
    # Six 1 m² faces over a UV area of 6 · 0.25 · 0.37: side = 20·√(6 / 0.555) rounded up to 4.
    assert n == int(np.ceil(20.0 * np.sqrt(6 / (6 * 0.25 * 0.37)) / 4) * 4)
    _, kind = furnace.rasterize_lightmap(0, uvs, n, n, 0, margin=3)
    counts = np.bincount(kind.ravel(), minlength=4)
    assert counts[lm.INSIDE] > 0 and counts[lm.FOOTPRINT] > 0 and counts[lm.GUTTER] > 0
    # Bilinear taps of random points inside every face are never empty or gutter.
    rng = np.random.default_rng(1)
    for x0, y0, x1, y1 in RECTS:
        pts = np.column_stack([rng.uniform(x0, x1, 500), rng.uniform(y0, y1, 500)])
        rows, cols, _ = lm.bilinear_taps(kind.shape, pts)
        assert np.isin(kind[rows, cols], (lm.INSIDE, lm.FOOTPRINT)).all()
    # margin 0: no gutter at all
    _, kind0 = furnace.rasterize_lightmap(0, uvs, n, n, 0, margin=0)
    assert (kind0 != lm.GUTTER).all()


def test_bilinear_helper_is_exact_on_planes():
    h, w = 8, 10
    j, i = np.mgrid[0:h, 0:w]
    img = np.stack([(i + 0.5) / w, (j + 0.5) / h, np.ones_like(i, float)], axis=-1)
    pts = np.array([[0.3, 0.4], [0.55, 0.81], [0.2, 0.2]])
    np.testing.assert_allclose(lm.bilinear(img, pts)[:, :2], pts, atol=1e-12)


def test_errors(furnace, tmp_path):
    uvs = atlas_uvs(RECTS)
    with pytest.raises(ValueError, match="shape"):
        furnace.write_lightmaps(0, uvs[:5], tmp_path, resolution=8)
    with pytest.raises(ValueError, match="exactly one"):
        furnace.write_lightmaps(0, uvs, tmp_path, resolution=8, texel_density=4.0)
    with pytest.raises(IndexError):
        furnace.rasterize_lightmap(3, uvs, 8, 8, 0)
    with pytest.raises(IndexError):
        furnace.rasterize_lightmap(0, uvs, 8, 8, 3)
    with pytest.raises(sthr.InvalidSettingsError):
        furnace.rasterize_lightmap(0, uvs, 0, 8, 0)
    bad = uvs.copy()
    bad[2, 0] = np.nan
    with pytest.raises(sthr.InvalidSceneError):
        furnace.rasterize_lightmap(0, bad, 8, 8, 0)
    with pytest.raises(sthr.Error):
        lm.read_lightmap(tmp_path / "missing.exr")


def test_object_names_cannot_escape_the_folder(tmp_path):
    v, fs, fi = scenes.closed_box_arrays()
    scene = sthr.Scene(frame_start=0, frame_count=1, fps=24.0)
    scene.add_object("../../../tmp/evil name", v, fs, fi, np.full((6, 3), 0.5), np.ones((6, 3)), np.eye(4))
    sol = sthr.solve(scene, sthr.Settings.preview())
    folder = tmp_path / "bake"
    info = sol.write_lightmaps(0, atlas_uvs(RECTS), folder, resolution=8)
    (path,) = info["files"]
    assert os.path.dirname(path) == str(folder)
    assert os.path.basename(path) == "_.._.._tmp_evil_name.0000.exr"
    assert os.listdir(tmp_path) == ["bake"]


def test_usd_helpers_author_time_samples(tmp_path):
    pxr = pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom, UsdShade

    import sthr.usd as su

    path = str(tmp_path / "s.usda")
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.Xform.Define(stage, "/root")
    UsdGeom.Xform.Define(stage, "/root/My_Obj")
    mesh = UsdGeom.Mesh.Define(stage, "/root/My_Obj/mesh")
    mesh.CreateFaceVertexCountsAttr([4, 4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 5, 2])
    UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("lm", pxr.Sdf.ValueTypeNames.TexCoord2fArray, "faceVarying")
    stage.GetPrimAtPath("/root/My_Obj").CreateAttribute(
        "userProperties:blender:object_name", pxr.Sdf.ValueTypeNames.String
    ).Set("My Obj")
    stage.SetDefaultPrim(stage.GetPrimAtPath("/root"))
    stage.GetRootLayer().Save()
    files = {5: str(tmp_path / "maps" / "My_Obj.0005.exr"), 6: str(tmp_path / "maps" / "My_Obj.0006.exr")}
    bound = su.add_lightmap_sequences(path, [su.LightmapSequence("My Obj", files, "lm")])
    assert bound == {"My Obj": ["/root/My_Obj/mesh"]}
    values = np.random.default_rng(0).random((2, 8, 3)).astype(np.float32)
    assert su.add_primvar_samples(path, "My Obj", "rad", 5, values) == ["/root/My_Obj/mesh"]
    with pytest.raises(ValueError):
        su.add_primvar_samples(path, "My Obj", "rad", 5, values[:, :7])
    with pytest.raises(KeyError):
        su.add_lightmap_sequences(path, [su.LightmapSequence("Nobody", files, "lm")])
    stage = Usd.Stage.Open(path)
    assert su.texture_file_samples(stage, "/root/sthr_lightmaps/My_Obj") == {
        5.0: "./maps/My_Obj.0005.exr",
        6.0: "./maps/My_Obj.0006.exr",
    }
    samples = su.primvar_samples(stage, "/root/My_Obj/mesh", "rad")
    assert sorted(samples) == [5.0, 6.0]
    np.testing.assert_allclose(samples[6.0][:, :3], values[1])
    prim = stage.GetPrimAtPath("/root/My_Obj/mesh")
    mat, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial(UsdShade.Tokens.preview)
    assert str(mat.GetPath()) == "/root/sthr_lightmaps/My_Obj"
