"""EXR lightmap movies in Blender: lightmap UVs, writing the sequences, and the materials that
show them (display) or final-gather from them in Cycles.

* **UVs**: the UV map named in the settings is used when the mesh has it; otherwise it is
  created with Blender's lightmap pack on that new layer only (the mesh's other UV maps, and
  which one is active and which renders, are left as they were).
* **Files**: ``<bake folder>/<object>.<frame:04>.exr`` written by ``sthr`` (half RGB, ZIP,
  atomic), at a resolution from the texel density.
* **Images**: one Image Sequence per object (Non-Color), read by Image Texture nodes with
  ``frame_start`` = first baked frame, ``frame_offset`` = first baked frame − 1 and
  ``frame_duration`` = frame count, so scene frame f shows file f.
* **Modes** (``scene.sthr.lightmap_mode``), applied through object-level material slot
  overrides so the objects' own materials are never edited:
  ``ORIGINAL`` (restored), ``DISPLAY`` (emission of the baked radiance on every slot),
  ``FINAL_GATHER`` (a per-object copy of each slot's material in which camera rays see the
  original surface and every other ray the baked radiance as emission — Light Path *Is Camera
  Ray* — with emission sampling off and Cycles set to one bounce, which the mode records and
  restores).
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np

from ..core.lightmap import LightmapSettings, corner_uvs, file_for_frame, safe_name
from ..core.paths import check_writable_folder, resolve_output_path
from ..core.scene import ExportedScene, ExportError
from . import compat

__all__ = [
    "CYCLES_FINAL_GATHER",
    "MODES",
    "RECORD",
    "clear_lightmaps",
    "ensure_uv_map",
    "install",
    "lightmapped_objects",
    "set_mode",
    "write_all",
]

#: Object ID property recording the lightmap wiring of a baked object.
RECORD = "sthr_lightmap"
#: Scene ID property keeping the Cycles settings that final-gather mode replaced.
SCENE_RECORD = "sthr_cycles_before_final_gather"
TAG = "sthr_bake"
MODES = ("ORIGINAL", "DISPLAY", "FINAL_GATHER")
#: File names Windows reserves for devices, whatever the extension (refused everywhere, so that
#: a bake folder made on one system opens on every other).
WINDOWS_RESERVED = frozenset(
    {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(10)), *(f"LPT{i}" for i in range(10))}
)

#: Cycles settings of final-gather mode: the camera hit is shaded by the real material with
#: direct light (next-event estimation), one bounce reaches the baked radiance and ends there.
CYCLES_FINAL_GATHER: dict[str, Any] = {
    "max_bounces": 1,
    "diffuse_bounces": 1,
    "glossy_bounces": 1,
    "transmission_bounces": 1,
    "volume_bounces": 0,
    "caustics_reflective": False,
    "caustics_refractive": False,
}


@dataclass
class WrittenLightmaps:
    """What :func:`write_all` produced, before it is wired into materials."""

    frame_start: int
    frame_count: int
    folder: str
    uv_map: str
    files: dict[str, list[str]] = field(default_factory=dict)
    resolution: dict[str, tuple[int, int]] = field(default_factory=dict)
    texels: dict[str, dict[str, int]] = field(default_factory=dict)
    created_uv: set[str] = field(default_factory=set)


# ------------------------------------------------------------------------------------------------
# UVs
# ------------------------------------------------------------------------------------------------


def _side_for(ob: bpy.types.Object, settings: LightmapSettings, uv_area: float) -> float:
    """Map side the texel density gives for UV coverage ``uv_area`` (world area, first frame)."""
    s = np.abs(np.array(ob.matrix_world.to_scale()))
    area = sum(p.area for p in ob.data.polygons) * float(np.prod(np.sort(s)[1:]))
    side = settings.texel_density * np.sqrt(max(area, 1e-12) / max(uv_area, 1e-6))
    return float(np.clip(side, settings.min_resolution, settings.max_resolution))


def _uv_area(me: bpy.types.Mesh) -> float:
    uv = np.empty(len(me.loops) * 2, np.float64)
    me.uv_layers.active.uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2)
    area = 0.0
    for p in me.polygons:
        q = uv[p.loop_start : p.loop_start + p.loop_total]
        area += 0.5 * abs(np.dot(q[:, 0], np.roll(q[:, 1], -1)) - np.dot(q[:, 1], np.roll(q[:, 0], -1)))
    return area


def _pack(me: bpy.types.Mesh, side: float) -> None:
    """Blender's lightmap pack into the active UV map, every face inset by 1.5 texels of a
    ``side``-texel map: neighbouring faces are then ≥ 3 texels apart, so the texels bilinear
    filtering reads from inside one face are never claimed by another."""
    from bl_operators.uvcalc_lightmap import lightmap_uvpack

    with contextlib.redirect_stdout(io.StringIO()):
        lightmap_uvpack(
            [me],
            PREF_SEL_ONLY=False,
            PREF_NEW_UVLAYER=False,
            PREF_PACK_IN_ONE=True,
            PREF_BOX_DIV=12,
            PREF_MARGIN_DIV=max(2, int(side / 1.5)),
        )


def ensure_uv_map(ob: bpy.types.Object, settings: LightmapSettings) -> bool:
    """Make sure ``ob``'s mesh has the lightmap UV map; True if it was created here."""
    me = ob.data
    name = settings.uv_map
    if name in me.uv_layers:
        return False
    if len(me.uv_layers) >= 8:
        raise ExportError(f"object '{ob.name}' already has 8 UV maps; cannot add the lightmap UV map '{name}'")
    layers = me.uv_layers
    prev_active = layers.active.name if layers.active is not None else None
    prev_render = [layer.name for layer in layers if layer.active_render]
    layer = layers.new(name=name, do_init=False)
    if layer is None:
        raise ExportError(f"object '{ob.name}': cannot add the UV map '{name}'")
    layers.active = layer
    try:
        # Pack for a first guess of the map size, then again for the size that layout gives.
        side = _side_for(ob, settings, 0.6)
        for _ in range(2):
            _pack(me, side)
            side = _side_for(ob, settings, _uv_area(me))
    except BaseException:
        layers.remove(layers[name])
        raise
    finally:
        if prev_active is not None and prev_active in layers:
            layers.active = layers[prev_active]
        for lay in layers:
            lay.active_render = lay.name in prev_render
    return True


def _loop_uvs(ob: bpy.types.Object, name: str) -> np.ndarray:
    """(loops, 2) UVs of map ``name`` on ``ob``'s evaluated mesh (the mesh the solver saw)."""
    dg = bpy.context.evaluated_depsgraph_get()
    ob_eval = ob.evaluated_get(dg)
    me = ob_eval.to_mesh()
    try:
        layer = me.uv_layers.get(name)
        if layer is None:
            raise ExportError(f"object '{ob.name}': the evaluated mesh has no UV map '{name}'")
        buf = np.empty(len(me.loops) * 2, np.float32)
        layer.uv.foreach_get("vector", buf)
    finally:
        ob_eval.to_mesh_clear()
    return buf.reshape(-1, 2).astype(np.float64)


def bake_folder(settings: LightmapSettings) -> str:
    """Absolute bake folder; a relative one (``//`` or plain) needs a saved .blend
    (``core.paths``)."""
    return resolve_output_path(settings.folder, bpy.data.filepath, "lightmap bake folder")


def _check_names(exported: ExportedScene) -> None:
    """Two objects whose names sanitise to the same file stem would overwrite each other (on
    Windows' and macOS' file systems also when they differ only in case), and a stem that is a
    Windows device name cannot be written there."""
    stems: dict[str, str] = {}
    for m in exported.meshes:
        if not m.baked:
            continue
        stem = safe_name(m.name)
        key = stem.casefold()  # Windows' and macOS' file systems ignore case: Box and box clash
        if key in stems:
            raise ExportError(
                f"objects '{stems[key]}' and '{m.name}' would write the same lightmap files ('{stem}.####.exr'); rename one"
            )
        if stem.split(".")[0].upper() in WINDOWS_RESERVED:
            raise ExportError(f"object '{m.name}': '{stem}.####.exr' is a device name on Windows; rename the object")
        stems[key] = m.name


def check_outputs(exported: ExportedScene, settings: LightmapSettings) -> str:
    """Everything about the lightmap output that can fail, checked before the solve: the
    folder (a saved .blend for a relative one; it can be created and written), the file names
    (frame numbers ≥ 0, no two objects on the same files) and room for a new UV map.  Returns
    the absolute folder."""
    settings.validate()
    folder = bake_folder(settings)
    if exported.frame_start < 0:
        raise ExportError(
            f"lightmap sequences need frame numbers ≥ 0 (the bake starts at frame {exported.frame_start})"
        )
    _check_names(exported)
    for m in exported.meshes:
        ob = bpy.data.objects.get(m.name) if m.baked else None
        if ob is not None and settings.uv_map not in ob.data.uv_layers and len(ob.data.uv_layers) >= 8:
            raise ExportError(
                f"object '{ob.name}' already has 8 UV maps; cannot add the lightmap UV map '{settings.uv_map}'"
            )
    check_writable_folder(folder, "lightmap bake folder")
    return folder


# ------------------------------------------------------------------------------------------------
# Writing
# ------------------------------------------------------------------------------------------------


def write_all(
    exported: ExportedScene,
    solution: Any,
    indices: Mapping[str, int],
    settings: LightmapSettings,
    header: Mapping[str, str],
) -> WrittenLightmaps:
    """Create missing lightmap UV maps and write every baked object's EXR sequence.

    On failure the UV maps created here are removed again and the error is raised.
    """
    settings.validate()
    folder = bake_folder(settings)
    _check_names(exported)
    if exported.frame_start < 0:
        raise ExportError("lightmap sequences need frame numbers ≥ 0")
    out = WrittenLightmaps(exported.frame_start, exported.frame_count, folder, settings.uv_map)
    try:
        for m in exported.meshes:
            if not m.baked:
                continue
            ob = bpy.data.objects[m.name]
            prev = ob.get(RECORD)
            if ensure_uv_map(ob, settings) or (prev is not None and prev.get("uv_created")):
                out.created_uv.add(m.name)
        for m in exported.meshes:
            if not m.baked:
                continue
            ob = bpy.data.objects[m.name]
            assert m.layout is not None
            uvs = corner_uvs(m.layout, _loop_uvs(ob, settings.uv_map))
            res = solution.write_lightmaps(
                indices[m.name],
                uvs,
                folder,
                texel_density=settings.texel_density,
                min_resolution=settings.min_resolution,
                max_resolution=settings.max_resolution,
                margin=settings.margin,
                header=dict(header),
            )
            out.files[m.name] = list(res["files"])
            out.resolution[m.name] = (int(res["width"]), int(res["height"]))
            out.texels[m.name] = dict(res["texels"])
    except BaseException:
        remove_uv_maps(out.created_uv, settings.uv_map, only_new=True)
        raise
    return out


def remove_uv_maps(names: set[str], uv_map: str, only_new: bool = False) -> None:
    for name in names:
        ob = bpy.data.objects.get(name)
        if ob is None or ob.type != "MESH":
            continue
        if only_new and ob.get(RECORD) is not None and ob[RECORD].get("uv_created"):
            continue  # made by an earlier bake, still in use
        layer = ob.data.uv_layers.get(uv_map)
        if layer is not None:
            ob.data.uv_layers.remove(layer)


# ------------------------------------------------------------------------------------------------
# Materials
# ------------------------------------------------------------------------------------------------


def _image_sequence(ob_name: str, first_file: str) -> bpy.types.Image:
    img = bpy.data.images.load(first_file, check_existing=False)
    img.name = f"STHR Lightmap {ob_name}"
    img.source = "SEQUENCE"
    img.colorspace_settings.name = "Non-Color"
    if bpy.data.filepath:
        img.filepath = _blend_relative(first_file)
    img[TAG] = True
    return img


def _blend_relative(path: str) -> str:
    """``path`` relative to the .blend (``//…``, ``/`` separators on every system, which Blender
    reads everywhere) where it can be, else absolute (unsaved file, or on Windows another drive,
    where no relative path exists and ``relpath`` raises)."""
    if not bpy.data.filepath:
        return path
    try:
        return bpy.path.relpath(path).replace("\\", "/")
    except ValueError:
        return path


def _lightmap_emission(
    nt: bpy.types.NodeTree, image: bpy.types.Image, uv_map: str, frame_start: int, frame_count: int, x: float
) -> bpy.types.NodeSocket:
    """UV Map → Image Texture (sequence) → Emission; returns the emission output."""
    uv = nt.nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    uv.location = (x - 600, -300)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = "STHR Lightmap"
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    tex.location = (x - 400, -300)
    iu = tex.image_user
    iu.frame_duration = frame_count
    iu.frame_start = frame_start
    iu.frame_offset = frame_start - 1  # file number = scene frame
    iu.use_cyclic = False
    iu.use_auto_refresh = True
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.name = emit.label = "STHR Baked Radiance"
    emit.inputs["Strength"].default_value = 1.0
    emit.location = (x - 100, -300)
    nt.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    return emit.outputs["Emission"]


def _display_material(ob_name: str, image: bpy.types.Image, uv_map: str, start: int, count: int) -> bpy.types.Material:
    mat = bpy.data.materials.new(f"STHR Lightmap Display {ob_name}")
    mat[TAG] = True
    nt = compat.node_tree(mat)
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (300, 0)
    nt.links.new(_lightmap_emission(nt, image, uv_map, start, count, 200), out.inputs["Surface"])
    mat.cycles.emission_sampling = "NONE"
    return mat


def _final_gather_material(
    original: bpy.types.Material | None, ob_name: str, image: bpy.types.Image, uv_map: str, start: int, count: int
) -> bpy.types.Material:
    """A copy of ``original`` whose surface is Mix(Is Camera Ray; baked emission, original)."""
    if original is not None:
        mat = original.copy()
        mat.name = f"{original.name} (STHR Final Gather {ob_name})"
    else:
        mat = bpy.data.materials.new(f"STHR Final Gather {ob_name}")
    mat[TAG] = True
    nt = compat.node_tree(mat)
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    if out is None:
        out = nt.nodes.new("ShaderNodeOutputMaterial")
    surface = out.inputs["Surface"]
    source = surface.links[0].from_socket if surface.is_linked else None
    if original is None:
        bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1.0)
        source = bsdf.outputs[0]
    x = out.location.x
    light_path = nt.nodes.new("ShaderNodeLightPath")
    light_path.location = (x - 400, 300)
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.name = mix.label = "STHR Final Gather"
    mix.location = (x - 150, 100)
    nt.links.new(light_path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    nt.links.new(_lightmap_emission(nt, image, uv_map, start, count, x - 150), mix.inputs[1])
    if source is not None:
        nt.links.new(source, mix.inputs[2])
    nt.links.new(mix.outputs["Shader"], surface)
    out.location.x = x + 150
    # The baked surfaces must not be sampled as lights: their radiance is reached by the
    # gather rays only, so nothing is counted twice.
    mat.cycles.emission_sampling = "NONE"
    return mat


def install(written: WrittenLightmaps, mode: str) -> None:
    """Wire the written sequences into images and per-object materials, then apply ``mode``."""
    for name, files in written.files.items():
        ob = bpy.data.objects[name]
        if not files:
            continue
        image = _image_sequence(name, files[0])
        start, count = written.frame_start, written.frame_count
        display = _display_material(name, image, written.uv_map, start, count)
        slots = [
            {"link": s.link, "object_material": (s.material.name if (s.link == "OBJECT" and s.material) else "")}
            for s in ob.material_slots
        ]
        originals = [s.material for s in ob.material_slots]
        fg = [_final_gather_material(m, name, image, written.uv_map, start, count).name for m in originals]
        ob[RECORD] = {
            "uv_map": written.uv_map,
            "uv_created": name in written.created_uv,
            "image": image.name,
            "display": display.name,
            "final_gather": fg,
            "slots": slots,
            "override": "ORIGINAL",
            "folder": _blend_relative(written.folder),
            "frame_start": start,
            "frame_count": count,
            "resolution": list(written.resolution[name]),
            "files": [os.path.basename(f) for f in files],
        }
    set_mode(bpy.context.scene, mode)


# ------------------------------------------------------------------------------------------------
# Modes and clearing
# ------------------------------------------------------------------------------------------------


def original_materials(ob: bpy.types.Object) -> list[bpy.types.Material | None]:
    """The materials of ``ob``'s slots as the user set them: while the Lightmaps mode is
    Display or Final Gather the slots hold the bake's own override materials (object-linked),
    and the record keeps what each slot was."""
    slots = list(ob.material_slots)
    rec = ob.get(RECORD)
    if rec is None or rec.get("override", "ORIGINAL") == "ORIGINAL":
        return [s.material for s in slots]
    saved = rec.to_dict().get("slots", [])
    data_materials = list(ob.data.materials) if ob.data is not None else []
    out: list[bpy.types.Material | None] = []
    for i, slot in enumerate(slots):
        prev = saved[i] if i < len(saved) else {"link": slot.link, "object_material": ""}
        if prev.get("link") == "OBJECT":
            name = prev.get("object_material", "")
            out.append(bpy.data.materials.get(name) if name else None)
        else:
            out.append(data_materials[i] if i < len(data_materials) else None)
    return out


def lightmapped_objects() -> list[bpy.types.Object]:
    """Objects that carry lightmap wiring."""
    return [ob for ob in bpy.data.objects if RECORD in ob]


def _apply_slots(ob: bpy.types.Object, rec: dict[str, Any], mode: str) -> None:
    slots = ob.material_slots
    if mode == "ORIGINAL":
        for slot, prev in zip(slots, rec["slots"]):
            slot.link = "OBJECT"
            slot.material = bpy.data.materials.get(prev["object_material"]) if prev["object_material"] else None
            slot.link = prev["link"]
    else:
        names = rec["final_gather"] if mode == "FINAL_GATHER" else [rec["display"]] * len(slots)
        for slot, mat_name in zip(slots, names):
            slot.link = "OBJECT"
            slot.material = bpy.data.materials.get(mat_name)
    rec["override"] = mode
    # Update in place: replacing the whole group would free it under anyone holding it.
    ob[RECORD]["override"] = mode


def _cycles_final_gather(scene: bpy.types.Scene, on: bool) -> None:
    cy = scene.cycles
    if on:
        if SCENE_RECORD not in scene:
            scene[SCENE_RECORD] = {k: getattr(cy, k) for k in CYCLES_FINAL_GATHER}
        for k, v in CYCLES_FINAL_GATHER.items():
            setattr(cy, k, v)
    elif SCENE_RECORD in scene:
        for k, v in scene[SCENE_RECORD].to_dict().items():
            setattr(cy, k, type(getattr(cy, k))(v))
        del scene[SCENE_RECORD]


def set_mode(scene: bpy.types.Scene, mode: str) -> None:
    """Show the objects' own materials, the baked lightmaps, or final-gather from them."""
    if mode not in MODES:
        raise ValueError(f"unknown lightmap mode {mode!r}")
    for ob in lightmapped_objects():
        rec = ob[RECORD].to_dict()
        if rec.get("override") != mode:
            _apply_slots(ob, rec, mode)
    _cycles_final_gather(scene, mode == "FINAL_GATHER" and bool(lightmapped_objects()))


def clear_lightmaps(remove_uv: bool = True) -> int:
    """Undo every object's lightmap wiring (files on disk are kept); returns the count."""
    count = 0
    for ob in lightmapped_objects():
        rec = ob[RECORD].to_dict()
        if rec.get("override", "ORIGINAL") != "ORIGINAL":
            _apply_slots(ob, rec, "ORIGINAL")
        for name in [*rec.get("final_gather", []), rec.get("display", "")]:
            mat = bpy.data.materials.get(name)
            if mat is not None and mat.get(TAG):
                bpy.data.materials.remove(mat)
        img = bpy.data.images.get(rec.get("image", ""))
        if img is not None and img.get(TAG):
            bpy.data.images.remove(img)
        if remove_uv and rec.get("uv_created") and ob.type == "MESH":
            layer = ob.data.uv_layers.get(rec.get("uv_map", ""))
            if layer is not None:
                ob.data.uv_layers.remove(layer)
        del ob[RECORD]
        count += 1
    for scene in bpy.data.scenes:
        _cycles_final_gather(scene, False)
    return count
