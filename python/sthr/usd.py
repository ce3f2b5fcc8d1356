"""USD post-processing for baked radiosity (needs ``pxr`` from usd-core; no Blender needed).

Blender's USD exporter writes the colour animation of a bake as a time-sampled primvar by
itself, but it cannot express a lightmap *movie*: an image-sequence texture becomes a
``UsdUVTexture`` with one static file, and a final-gather (Light Path) material has no
UsdPreviewSurface equivalent.  :func:`add_lightmap_sequences` therefore authors, per baked
object, a material whose ``UsdUVTexture.inputs:file`` carries one time sample per frame (the
frame's EXR, as a path relative to the layer) read through the object's lightmap UV primvar,
feeding ``emissiveColor`` of a black UsdPreviewSurface, and binds it for the ``preview``
purpose (by default): preview renderers show the baked lighting, full renders keep the
exporter's original material binding.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

__all__ = [
    "LightmapSequence",
    "add_lightmap_sequences",
    "add_primvar_samples",
    "find_object_meshes",
    "texture_file_samples",
]


@dataclass
class LightmapSequence:
    """One object's lightmap movie.

    Attributes:
        object_name: the Blender object name (matched against ``userProperties:blender:object_name``
            or the prim name the exporter derived from it).
        files: Blender frame number → absolute path of that frame's EXR.
        uv_map: name of the lightmap UV map (the mesh's ``primvars:<uv_map>``).
    """

    object_name: str
    files: Mapping[int, str]
    uv_map: str
    extra: dict[str, str] = field(default_factory=dict)


def _valid_identifier(name: str) -> str:
    from pxr import Tf

    return Tf.MakeValidIdentifier(name)


def find_object_meshes(stage, object_name: str) -> list:
    """Mesh prims written for the Blender object ``object_name`` (its own mesh prims only)."""
    from pxr import UsdGeom

    ident = _valid_identifier(object_name)
    found = []
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        owner = prim.GetParent()
        attr = owner.GetAttribute("userProperties:blender:object_name")
        name = attr.Get() if attr and attr.HasAuthoredValue() else None
        if name == object_name or (name is None and owner.GetName() == ident):
            found.append(prim)
    return found


def _uv_primvar(mesh, uv_map: str):
    from pxr import UsdGeom

    api = UsdGeom.PrimvarsAPI(mesh)
    for candidate in (uv_map, _valid_identifier(uv_map)):
        pv = api.GetPrimvar(candidate)
        if pv and pv.IsDefined():
            return pv.GetPrimvarName()
    raise KeyError(f"mesh {mesh.GetPath()} has no UV primvar '{uv_map}'")


def _relative(path: str, layer_dir: str) -> str:
    """Asset path of ``path`` relative to the layer's folder (``./`` or ``../``, ``/`` separators);
    absolute where no relative path exists (Windows: another drive)."""
    path = os.path.abspath(path)
    try:
        rel = os.path.relpath(path, layer_dir)
    except ValueError:
        return path.replace(os.sep, "/")
    rel = rel.replace(os.sep, "/")
    return rel if rel.startswith("../") else "./" + rel


def add_lightmap_sequences(
    usd_path: str,
    sequences: Iterable[LightmapSequence],
    purpose: str = "preview",
    scope: str = "/sthr_lightmaps",
) -> dict[str, list[str]]:
    """Author time-sampled lightmap materials in the USD file ``usd_path`` (saved in place).

    Returns {object name: [prim paths of the meshes bound]}.  Raises ``KeyError`` when an
    object has no mesh prim or no lightmap UV primvar.
    """
    from pxr import Sdf, Usd, UsdGeom, UsdShade

    stage = Usd.Stage.Open(usd_path)
    layer_dir = os.path.dirname(os.path.abspath(usd_path))
    default = stage.GetDefaultPrim()
    root = default.GetPath() if default else Sdf.Path.absoluteRootPath
    scope_path = root.AppendPath(scope.lstrip("/")) if scope.startswith("/") else root.AppendChild(scope)
    UsdGeom.Scope.Define(stage, scope_path)
    token = {"preview": UsdShade.Tokens.preview, "full": UsdShade.Tokens.full, "all": UsdShade.Tokens.allPurpose}[
        purpose
    ]
    bound: dict[str, list[str]] = {}
    frames_all: list[int] = []
    for seq in sequences:
        meshes = find_object_meshes(stage, seq.object_name)
        if not meshes:
            raise KeyError(f"no mesh prim for object '{seq.object_name}' in {usd_path}")
        mat_path = scope_path.AppendChild(_valid_identifier(seq.object_name))
        mat = UsdShade.Material.Define(stage, mat_path)
        surf = UsdShade.Shader.Define(stage, mat_path.AppendChild("PreviewSurface"))
        surf.CreateIdAttr("UsdPreviewSurface")
        surf.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((0.0, 0.0, 0.0))
        surf.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
        surf.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(0)
        tex = UsdShade.Shader.Define(stage, mat_path.AppendChild("Lightmap"))
        tex.CreateIdAttr("UsdUVTexture")
        file_in = tex.CreateInput("file", Sdf.ValueTypeNames.Asset)
        for frame in sorted(seq.files):
            file_in.Set(Sdf.AssetPath(_relative(seq.files[frame], layer_dir)), Usd.TimeCode(frame))
            frames_all.append(frame)
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("raw")
        tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("clamp")
        tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
        rgb = tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        surf.CreateInput("emissiveColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
        mat.CreateSurfaceOutput().ConnectToSource(surf.ConnectableAPI(), "surface")
        paths = []
        for mesh in meshes:
            reader_path = mat_path.AppendChild("LightmapUV")
            reader = UsdShade.Shader.Define(stage, reader_path)
            reader.CreateIdAttr("UsdPrimvarReader_float2")
            reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set(_uv_primvar(mesh, seq.uv_map))
            st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
            tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
            binding = UsdShade.MaterialBindingAPI.Apply(mesh)
            binding.Bind(mat, UsdShade.Tokens.strongerThanDescendants, token)
            paths.append(str(mesh.GetPath()))
        prim = mat.GetPrim()
        prim.SetCustomDataByKey("sthr:object", seq.object_name)
        for k, v in seq.extra.items():
            prim.SetCustomDataByKey(f"sthr:{k}", v)
        bound[seq.object_name] = paths
    if frames_all:
        lo, hi = min(frames_all), max(frames_all)
        if not stage.HasAuthoredTimeCodeRange() or stage.GetStartTimeCode() > lo or stage.GetEndTimeCode() < hi:
            stage.SetStartTimeCode(min(lo, stage.GetStartTimeCode()) if stage.HasAuthoredTimeCodeRange() else lo)
            stage.SetEndTimeCode(max(hi, stage.GetEndTimeCode()) if stage.HasAuthoredTimeCodeRange() else hi)
    stage.GetRootLayer().Save()
    return bound


def add_primvar_samples(
    usd_path: str,
    object_name: str,
    name: str,
    frame_start: int,
    values,
) -> list[str]:
    """Author ``primvars:<name>`` (color4f[], faceVarying) with one time sample per frame on the
    mesh prims of ``object_name``: ``values`` is (frames, corners, 3 or 4), corners in the
    mesh's face-vertex order (Blender's loop order), frame k at time code ``frame_start + k``.

    Blender's exporter writes such a Geometry-Nodes-evaluated colour attribute with its
    current-frame value only (Blender 4.2 writes it as color3f[]); this replaces that
    with the full animation, as color4f[] in every version.  Returns the prim
    paths written; raises ``KeyError``/``ValueError`` when the object or its corner count does
    not match.
    """
    import numpy as np
    from pxr import Sdf, Usd, UsdGeom, Vt

    vals = np.asarray(values, dtype=np.float32)
    if vals.ndim != 3 or vals.shape[2] not in (3, 4):
        raise ValueError(f"values must be (frames, corners, 3|4), got {vals.shape}")
    if vals.shape[2] == 3:
        vals = np.concatenate([vals, np.ones(vals.shape[:2] + (1,), np.float32)], axis=2)
    stage = Usd.Stage.Open(usd_path)
    meshes = find_object_meshes(stage, object_name)
    if not meshes:
        raise KeyError(f"no mesh prim for object '{object_name}' in {usd_path}")
    written = []
    for mesh in meshes:
        counts = UsdGeom.Mesh(mesh).GetFaceVertexCountsAttr().Get()
        corners = int(sum(counts)) if counts is not None else 0
        if corners != vals.shape[1]:
            raise ValueError(f"{mesh.GetPath()} has {corners} face corners, the values {vals.shape[1]}")
        api = UsdGeom.PrimvarsAPI(mesh)
        old = api.GetPrimvar(name)
        if old and old.GetTypeName() != Sdf.ValueTypeNames.Color4fArray:
            # Blender 4.2's exporter writes the attribute as color3f[]; a primvar keeps its type.
            mesh.RemoveProperty(old.GetAttr().GetName())
        pv = api.CreatePrimvar(name, Sdf.ValueTypeNames.Color4fArray, UsdGeom.Tokens.faceVarying)
        attr = pv.GetAttr()
        attr.Clear()
        for k in range(vals.shape[0]):
            attr.Set(Vt.Vec4fArray.FromNumpy(vals[k]), Usd.TimeCode(frame_start + k))
        written.append(str(mesh.GetPath()))
    stage.GetRootLayer().Save()
    return written


def primvar_samples(stage, prim_path: str, name: str) -> dict[float, "object"]:
    """Time → value (numpy array) of ``primvars:<name>`` on a prim."""
    import numpy as np
    from pxr import UsdGeom

    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(prim_path)).GetPrimvar(name)
    attr = pv.GetAttr()
    return {t: np.array(attr.Get(t)) for t in attr.GetTimeSamples()}


def texture_file_samples(stage, material_path: str) -> dict[float, str]:
    """Time → authored file path of the ``Lightmap`` texture of a material written above."""
    from pxr import UsdShade

    tex = UsdShade.Shader(stage.GetPrimAtPath(f"{material_path}/Lightmap"))
    attr = tex.GetInput("file").GetAttr()
    return {t: attr.Get(t).path for t in attr.GetTimeSamples()}
