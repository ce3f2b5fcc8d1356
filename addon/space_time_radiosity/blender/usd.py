"""USD export of a baked scene: Blender's exporter, then ``sthr.usd`` for the lightmaps.

Blender's exporter writes the objects with their own materials.  What it cannot write is added
with usd-core afterwards (bpy.types.USDHook does not work with the PyPI bpy): per object a material
whose ``UsdUVTexture`` file is time-sampled, one EXR per frame, bound for the preview purpose.
Blender 5.0's exporter writes the Geometry-Nodes-evaluated colour attribute ``sthr_radiance``
with the current frame's value only (measured: no time samples), so the post-process also
authors ``primvars:sthr_radiance`` (color4f[], faceVarying) with one sample per baked frame
from the bake's holder mesh.  The export runs with lightmap mode ORIGINAL and Display
Radiosity off, and restores both.
"""

from __future__ import annotations

import os
from typing import Any

import bpy

from . import lightmaps

__all__ = ["export_usd", "output_path"]


def output_path(filepath: str) -> str:
    """Absolute path of the USD file: the one rule of ``core.paths`` (a relative path needs a
    saved .blend), and its folder must be writable.  Raises ``ExportError``."""
    from ..core.paths import check_writable_folder, resolve_output_path

    path = resolve_output_path(filepath, bpy.data.filepath, "USD file")
    check_writable_folder(os.path.dirname(path), "USD folder")
    return path


def export_usd(context: bpy.types.Context, filepath: str, **exporter_options: Any) -> dict[str, Any]:
    """Export ``context.scene`` over its frame range to ``filepath`` (a Blender path) and add
    the lightmap sequences.  Returns {"filepath", "objects": {name: [mesh prim paths]}}.

    ``exporter_options`` are passed on to ``bpy.ops.wm.usd_export`` (defaults: animation,
    materials, mesh colours, render evaluation).
    """
    from ..native import load_sthr

    load_sthr()
    from sthr.usd import LightmapSequence, add_lightmap_sequences, add_primvar_samples

    from . import bake_back

    scene = context.scene
    path = output_path(filepath)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    options: dict[str, Any] = {
        "export_animation": True,
        "export_materials": True,
        "export_mesh_colors": True,
        "evaluation_mode": "RENDER",
        "selected_objects_only": False,
        # Keep UV map names (the lightmap UV map must not become ``st``).
        "rename_uvmaps": False,
    }
    options.update(exporter_options)
    props = scene.sthr
    mode, display = props.lightmap_mode, props.display_radiosity
    try:
        if mode != "ORIGINAL":
            lightmaps.set_mode(scene, "ORIGINAL")
        if display:
            from . import bake_back

            bake_back.set_display(False)
        result = bpy.ops.wm.usd_export(filepath=path, **options)
    finally:
        if mode != "ORIGINAL":
            lightmaps.set_mode(scene, mode)
        if display:
            from . import bake_back

            bake_back.set_display(True)
    if "FINISHED" not in result:
        raise RuntimeError(f"Blender's USD export of {path} failed: {result}")
    colours: dict[str, list[str]] = {}
    for ob in bake_back.baked_objects():
        loops = playback_frames(ob)
        if loops is not None:
            start = int(ob[bake_back.RECORD].get("frame_start", scene.frame_start))
            colours[ob.name] = add_primvar_samples(path, ob.name, bake_back.ATTR, start, loops)
    sequences = []
    for ob in lightmaps.lightmapped_objects():
        rec = ob[lightmaps.RECORD].to_dict()
        folder = os.path.abspath(bpy.path.abspath(rec["folder"]))
        start = int(rec["frame_start"])
        files = {start + k: os.path.join(folder, f) for k, f in enumerate(rec["files"])}
        sequences.append(
            LightmapSequence(ob.name, files, rec["uv_map"], extra={"resolution": "x".join(map(str, rec["resolution"]))})
        )
    bound = add_lightmap_sequences(path, sequences) if sequences else {}
    return {"filepath": path, "objects": bound, "colours": colours}


def playback_frames(ob: bpy.types.Object):
    """The baked (frames, loops, 3) radiance of ``ob`` read from its holder mesh, or None."""
    import numpy as np

    from . import bake_back

    mod = bake_back._modifier(ob)
    if mod is None or mod.node_group is None:
        return None
    holder = mod[bake_back._socket_id(mod.node_group, bake_back._IN_HOLDER)]
    frames = int(ob[bake_back.RECORD].get("frame_count", 0))
    if holder is None or frames <= 0:
        return None
    co = np.empty(len(holder.data.vertices) * 3, np.float32)
    holder.data.vertices.foreach_get("co", co)
    return co.reshape(frames, -1, 3)
