"""sthr.usd across Blender versions and file systems: the colour primvar Blender 4.2's exporter
writes as color3f[] is replaced, and texture paths survive a lightmap folder on another drive
(Windows, where no relative path exists)."""

from __future__ import annotations

import os

import numpy as np
import pytest

import sthr.usd as su


def test_a_color3f_primvar_from_the_exporter_is_replaced_by_color4f_samples(tmp_path):
    pytest.importorskip("pxr")
    from pxr import Sdf, Usd, UsdGeom, Vt

    path = str(tmp_path / "s.usda")
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.Xform.Define(stage, "/root")
    UsdGeom.Xform.Define(stage, "/root/Box")
    mesh = UsdGeom.Mesh.Define(stage, "/root/Box/Box")
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    # What Blender 4.2's exporter writes for the evaluated FLOAT_COLOR corner attribute.
    old = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("rad", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.faceVarying)
    old.Set(Vt.Vec3fArray([(9, 9, 9)] * 4))
    stage.SetDefaultPrim(stage.GetPrimAtPath("/root"))
    stage.GetRootLayer().Save()
    values = np.random.default_rng(1).random((3, 4, 3)).astype(np.float32)
    assert su.add_primvar_samples(path, "Box", "rad", 1, values) == ["/root/Box/Box"]
    stage = Usd.Stage.Open(path)
    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/root/Box/Box")).GetPrimvar("rad")
    assert pv.GetTypeName() == Sdf.ValueTypeNames.Color4fArray
    assert pv.GetInterpolation() == UsdGeom.Tokens.faceVarying
    samples = su.primvar_samples(stage, "/root/Box/Box", "rad")
    assert sorted(samples) == [1.0, 2.0, 3.0]
    np.testing.assert_allclose(samples[2.0][:, :3], values[1])
    np.testing.assert_allclose(samples[2.0][:, 3], 1.0)
    assert pv.GetAttr().Get() is None  # no default value left from the exporter: samples only


def test_texture_paths_are_relative_with_forward_slashes(tmp_path):
    layer = tmp_path / "usd"
    assert su._relative(str(tmp_path / "usd" / "maps" / "a.0001.exr"), str(layer)) == "./maps/a.0001.exr"
    assert su._relative(str(tmp_path / "bake" / "a.0001.exr"), str(layer)) == "../bake/a.0001.exr"


def test_texture_paths_on_another_drive_stay_absolute(tmp_path, monkeypatch):
    def other_drive(path: str, start: str | None = None) -> str:  # what ntpath.relpath raises
        raise ValueError("path is on mount 'D:', start on mount 'C:'")

    monkeypatch.setattr(os.path, "relpath", other_drive)
    target = str(tmp_path / "bake" / "a.0001.exr")
    assert su._relative(target, str(tmp_path / "usd")) == target.replace(os.sep, "/")
