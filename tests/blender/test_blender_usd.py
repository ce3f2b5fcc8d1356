"""USD export of a bake: Blender's exporter plus the sthr post-process, read back with pxr."""

from __future__ import annotations

import os

import bpy
import numpy as np
import pytest
from blender_helpers import read_radiance
from test_blender_lightmap import FIRST, FRAMES, bake_with_lightmaps, cornell_scene

from space_time_radiosity.blender import usd

pytestmark = pytest.mark.needs_sthr
pxr = pytest.importorskip("pxr")


def test_usd_has_colour_and_texture_time_samples(empty_scene, tmp_path):
    from pxr import Usd, UsdGeom, UsdShade

    room, box = cornell_scene()
    bpy.context.scene.sthr.export_usd = True  # the bake panel's option
    bpy.context.scene.sthr.usd_filepath = "//out/scene.usda"
    bake_with_lightmaps(tmp_path)
    from space_time_radiosity import operators

    auto = operators.last_bake["usd"]["filepath"]
    assert os.path.isfile(auto) and auto == str(tmp_path / "out" / "scene.usda")

    # The Python API, into another folder (paths must stay relative to the layer).
    path = str(tmp_path / "usd" / "shot.usdc")
    result = usd.export_usd(bpy.context, path)
    assert set(result["objects"]) == {"Room", "Box"}
    stage = Usd.Stage.Open(path)
    frames = list(range(FIRST, FIRST + FRAMES))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (FIRST, FIRST + FRAMES - 1)
    for ob in (room, box):
        (mesh_path,) = result["objects"][ob.name]
        mesh = stage.GetPrimAtPath(mesh_path)
        # Colour animation: one faceVarying sample per frame, equal to the baked corner colours.
        pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("sthr_radiance")
        assert pv.GetInterpolation() == UsdGeom.Tokens.faceVarying
        assert pv.GetAttr().GetTimeSamples() == [float(f) for f in frames]
        for f in frames:
            want = read_radiance(ob, f)
            got = np.array(pv.Get(Usd.TimeCode(f)))[:, :3]
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
        values = [np.array(pv.Get(Usd.TimeCode(f))) for f in frames]
        assert np.abs(values[-1] - values[0]).max() > 0.1  # the lamp brightens
        # Lightmaps: a time-sampled texture path per frame, relative to the layer, existing.
        material, _ = UsdShade.MaterialBindingAPI(mesh).ComputeBoundMaterial(UsdShade.Tokens.preview)
        tex = UsdShade.Shader(stage.GetPrimAtPath(f"{material.GetPath()}/Lightmap"))
        file_attr = tex.GetInput("file").GetAttr()
        assert file_attr.GetTimeSamples() == [float(f) for f in frames]
        for f in frames:
            asset = file_attr.Get(Usd.TimeCode(f))
            assert asset.path == f"../sthr_bake/{ob.name}.{f:04d}.exr"
            assert os.path.isfile(asset.resolvedPath)
        reader = tex.GetInput("st").GetConnectedSources()[0][0].source
        assert UsdShade.Shader(reader.GetPrim()).GetInput("varname").Get() == "sthr_lightmap"
        assert UsdGeom.PrimvarsAPI(mesh).GetPrimvar("sthr_lightmap").GetInterpolation() == "faceVarying"
        emissive = UsdShade.Shader(stage.GetPrimAtPath(f"{material.GetPath()}/PreviewSurface")).GetInput("emissiveColor")
        assert emissive.GetConnectedSources()[0][0].source.GetPrim() == tex.GetPrim()
        # Full renders keep the exporter's own material.
        full, _ = UsdShade.MaterialBindingAPI(mesh).ComputeBoundMaterial(UsdShade.Tokens.full)
        assert full.GetPath() != material.GetPath()
    # The export left the scene's modes alone.
    assert bpy.context.scene.sthr.lightmap_mode == "ORIGINAL"
