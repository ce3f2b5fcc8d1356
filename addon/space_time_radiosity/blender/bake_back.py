"""Write a solution back into Blender as per-corner colour animation, and undo it.

Playback (notes/blender.md §2, approach D, measured fastest to author and to play): the radiance
of every frame is stored in one *holder* mesh whose F·n vertex positions are the RGB values
(frame-major, n = loops of the baked mesh), kept alive by a reference from the baked object's
Geometry Nodes modifier.  The shared node group samples the holder at
``clamp(floor(frame − frame_start), 0, F − 1)·n + corner index`` and stores the value as the
FLOAT_COLOR corner attribute :data:`ATTR`, which Cycles and EEVEE read through an Attribute node
and the viewport through the active colour attribute (a placeholder of the same name on the
original mesh).  Everything lives in the .blend, so it survives save and reload.

Display radiosity: the same modifier has a boolean input that, when on, stores the original
material indices in :data:`MATERIAL_INDEX_ATTR` and assigns the shared emission material fed by
:data:`ATTR`.  The original materials are never touched, so switching it off restores them.

Every data-block the bake creates is tagged with the ID property :data:`TAG`; each baked object
carries a record (:data:`RECORD`) of what was changed on it, which :func:`clear_bake` undoes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.mesh import corner_to_loop_values
from ..core.scene import ExportedScene, ExportError
from . import compat

__all__ = [
    "ATTR",
    "MATERIAL_INDEX_ATTR",
    "apply_solution",
    "baked_objects",
    "clear_bake",
    "has_bake",
    "set_display",
]

#: Corner colour attribute holding the baked radiance.
ATTR = "sthr_radiance"
#: Face attribute keeping the original material index while display mode is on.
MATERIAL_INDEX_ATTR = "sthr_material_index"
#: ID property tagging every data-block the bake created.
TAG = "sthr_bake"
#: Object ID property recording what the bake changed on a baked object.
RECORD = "sthr_baked"
MODIFIER_NAME = "Space-Time Radiosity"
NODE_GROUP_NAME = "STHR Radiance Playback"
DISPLAY_MATERIAL_NAME = "STHR Display Radiosity"
#: Version of the node group layout; a group with another version is rebuilt.
NODE_GROUP_VERSION = 1

# Interface socket names of the playback group.
_IN_HOLDER = "Radiance Frames"
_IN_START = "Frame Start"
_IN_COUNT = "Frame Count"
_IN_CORNERS = "Corner Count"
_IN_DISPLAY = "Display Radiosity"


@dataclass
class BakeBackStats:
    """What :func:`apply_solution` wrote."""

    objects: int = 0
    corners: int = 0
    frames: int = 0
    holder_bytes: int = 0


# ------------------------------------------------------------------------------------------------
# Shared data-blocks
# ------------------------------------------------------------------------------------------------


def _tagged(collection: bpy.types.bpy_prop_collection, name: str) -> bpy.types.ID | None:
    for idb in collection:
        if idb.get(TAG) and idb.name.startswith(name):
            return idb
    return None


def display_material() -> bpy.types.Material:
    """The shared emission material fed by the baked attribute (created on first use)."""
    mat = _tagged(bpy.data.materials, DISPLAY_MATERIAL_NAME)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(DISPLAY_MATERIAL_NAME)
    mat[TAG] = True
    nt = compat.node_tree(mat)
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = ATTR
    attr.location = (-400, 0)
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (250, 0)
    nt.links.new(attr.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    if hasattr(mat, "cycles"):
        # The baked surfaces must not become light sources for Cycles' next-event estimation.
        mat.cycles.emission_sampling = "NONE"
    return mat


def playback_node_group() -> bpy.types.GeometryNodeTree:
    """The shared Geometry Nodes group that plays the holder's frames (created on first use)."""
    exact = compat.has_integer_math()
    for ng in bpy.data.node_groups:  # a group of another layout or index maths is not reused
        if (
            ng.get(TAG)
            and ng.name.startswith(NODE_GROUP_NAME)
            and ng.get("version") == NODE_GROUP_VERSION
            and bool(ng.get("exact_index", True)) == exact
        ):
            return ng
    ng = bpy.data.node_groups.new(NODE_GROUP_NAME, "GeometryNodeTree")
    ng[TAG] = True
    ng["version"] = NODE_GROUP_VERSION
    # Without the Integer Math node (Blender 4.2) the index maths is float32: exact below 2^24
    # values per object, which check_playback_size enforces.
    ng["exact_index"] = exact
    int_math = "FunctionNodeIntegerMath" if exact else "ShaderNodeMath"
    ng.is_modifier = True
    iface = ng.interface
    iface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    iface.new_socket(_IN_HOLDER, in_out="INPUT", socket_type="NodeSocketObject")
    iface.new_socket(_IN_START, in_out="INPUT", socket_type="NodeSocketInt")
    iface.new_socket(_IN_COUNT, in_out="INPUT", socket_type="NodeSocketInt")
    iface.new_socket(_IN_CORNERS, in_out="INPUT", socket_type="NodeSocketInt")
    iface.new_socket(_IN_DISPLAY, in_out="INPUT", socket_type="NodeSocketBool")
    iface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")

    nodes, links = ng.nodes, ng.links
    gin = nodes.new("NodeGroupInput")
    gout = nodes.new("NodeGroupOutput")

    def node(kind: str, x: float, y: float, **props: object) -> bpy.types.Node:
        n = nodes.new(kind)
        n.location = (x, y)
        for k, v in props.items():
            setattr(n, k, v)
        return n

    # Frame index k = clamp(floor(frame − start), 0, count − 1).
    time = node("GeometryNodeInputSceneTime", -1200, -300)
    sub = node("ShaderNodeMath", -1000, -300, operation="SUBTRACT")
    links.new(time.outputs["Frame"], sub.inputs[0])
    links.new(gin.outputs[_IN_START], sub.inputs[1])
    to_int = node("FunctionNodeFloatToInt", -820, -300, rounding_mode="FLOOR")
    links.new(sub.outputs[0], to_int.inputs[0])
    last = node(int_math, -820, -500, operation="SUBTRACT")
    links.new(gin.outputs[_IN_COUNT], last.inputs[0])
    last.inputs[1].default_value = 1
    lo = node(int_math, -640, -300, operation="MAXIMUM")
    links.new(to_int.outputs[0], lo.inputs[0])
    lo.inputs[1].default_value = 0
    hi = node(int_math, -460, -300, operation="MINIMUM")
    links.new(lo.outputs[0], hi.inputs[0])
    links.new(last.outputs[0], hi.inputs[1])
    # Holder index = k · n + corner index (integer maths: exact beyond 2^24).
    index = node("GeometryNodeInputIndex", -460, -500)
    mad = node(int_math, -280, -300, operation="MULTIPLY_ADD")
    links.new(hi.outputs[0], mad.inputs[0])
    links.new(gin.outputs[_IN_CORNERS], mad.inputs[1])
    links.new(index.outputs[0], mad.inputs[2])
    # Sample the holder's positions (= RGB radiance).
    info = node("GeometryNodeObjectInfo", -460, 0, transform_space="ORIGINAL")
    links.new(gin.outputs[_IN_HOLDER], info.inputs["Object"])
    pos = node("GeometryNodeInputPosition", -460, -150)
    sample = node("GeometryNodeSampleIndex", -100, -100, data_type="FLOAT_VECTOR", domain="POINT", clamp=True)
    links.new(info.outputs["Geometry"], sample.inputs["Geometry"])
    links.new(pos.outputs[0], sample.inputs["Value"])
    links.new(mad.outputs[0], sample.inputs["Index"])
    store = node("GeometryNodeStoreNamedAttribute", 100, 100, data_type="FLOAT_COLOR", domain="CORNER")
    store.inputs["Name"].default_value = ATTR
    links.new(gin.outputs["Geometry"], store.inputs["Geometry"])
    links.new(sample.outputs[0], store.inputs["Value"])
    # Display radiosity: keep the material indices, then assign the emission material.
    keep = node("GeometryNodeStoreNamedAttribute", 300, -100, data_type="INT", domain="FACE")
    keep.inputs["Name"].default_value = MATERIAL_INDEX_ATTR
    mat_index = node("GeometryNodeInputMaterialIndex", 100, -250)
    links.new(store.outputs[0], keep.inputs["Geometry"])
    links.new(mat_index.outputs[0], keep.inputs["Value"])
    set_mat = node("GeometryNodeSetMaterial", 500, -100)
    set_mat.inputs["Material"].default_value = display_material()
    links.new(keep.outputs[0], set_mat.inputs["Geometry"])
    switch = node("GeometryNodeSwitch", 700, 100, input_type="GEOMETRY")
    links.new(gin.outputs[_IN_DISPLAY], switch.inputs["Switch"])
    links.new(store.outputs[0], switch.inputs["False"])
    links.new(set_mat.outputs[0], switch.inputs["True"])
    links.new(switch.outputs[0], gout.inputs["Geometry"])
    gin.location, gout.location = (-1400, 0), (900, 100)
    return ng


def check_playback_size(exported: ExportedScene) -> None:
    """Raise :class:`ExportError` if an object has more frames × corners than playback can index."""
    limit = compat.playback_value_limit()
    if limit is None:
        return
    for m in exported.meshes:
        if not m.baked or m.layout is None:
            continue
        values = exported.frame_count * m.layout.loop_count
        if values > limit:
            raise ExportError(
                f"object '{m.name}': {exported.frame_count} frames × {m.layout.loop_count} corners exceeds "
                f"the {limit} values colour playback can index in this Blender (4.5 and later have no such limit)"
            )


def _socket_id(ng: bpy.types.NodeTree, name: str) -> str:
    for item in ng.interface.items_tree:
        if item.item_type == "SOCKET" and item.in_out == "INPUT" and item.name == name:
            return item.identifier
    raise KeyError(name)


# ------------------------------------------------------------------------------------------------
# Queries
# ------------------------------------------------------------------------------------------------


def baked_objects() -> list[bpy.types.Object]:
    """Objects that carry a bake record."""
    return [ob for ob in bpy.data.objects if RECORD in ob]


def has_bake() -> bool:
    """True if any object carries a bake (colour animation or lightmaps)."""
    return any(RECORD in ob or "sthr_lightmap" in ob for ob in bpy.data.objects)


def _modifier(ob: bpy.types.Object) -> bpy.types.NodesModifier | None:
    rec = ob.get(RECORD)
    name = rec.get("modifier", MODIFIER_NAME) if rec is not None else MODIFIER_NAME
    mod = ob.modifiers.get(name)
    return mod if mod is not None and mod.type == "NODES" else None


# ------------------------------------------------------------------------------------------------
# Writing
# ------------------------------------------------------------------------------------------------


def _make_holder(name: str, loop_values: np.ndarray) -> bpy.types.Object:
    """A mesh object (linked to no scene) whose F·n vertex positions are the RGB frames."""
    frames, n, _ = loop_values.shape
    me = bpy.data.meshes.new(f"{name}.sthr_frames")
    me[TAG] = True
    me.vertices.add(frames * n)
    me.vertices.foreach_set("co", np.ascontiguousarray(loop_values, dtype=np.float32).ravel())
    me.update()
    holder = bpy.data.objects.new(me.name, me)
    holder[TAG] = True
    return holder


def _remove_holder(holder: bpy.types.Object) -> None:
    me = holder.data
    bpy.data.objects.remove(holder)
    if me is not None and me.users == 0:
        bpy.data.meshes.remove(me)


def apply_solution(
    exported: ExportedScene,
    corner_radiance: Mapping[str, np.ndarray],
    display: bool = False,
) -> BakeBackStats:
    """Install the playback of ``corner_radiance`` (per object: frames × solver corners × 3).

    The new frames are written first; only when that succeeded is the previous bake cleared and
    the new one wired up, so a failure leaves the previous state.
    """
    check_playback_size(exported)
    stats = BakeBackStats(frames=exported.frame_count)
    holders: dict[str, bpy.types.Object] = {}
    try:
        for m in exported.meshes:
            if not m.baked:  # area lights, and geometry that cannot hold a bake
                continue
            values = corner_radiance[m.name]
            if m.layout is None:
                raise ValueError(f"object '{m.name}' has no face layout")
            loops = corner_to_loop_values(m.layout, np.asarray(values)[..., :3])
            holders[m.name] = _make_holder(m.name, loops)
            stats.corners += loops.shape[1]
            stats.holder_bytes += loops.size * 4
        ng = playback_node_group()
    except BaseException:
        for holder in holders.values():
            _remove_holder(holder)
        raise

    clear_bake(keep_shared=True, keep_holders=set(holders.values()))
    try:
        _install(exported, holders, ng, display, stats)
    except BaseException:
        # Not expected (the exporter checked the objects are editable): leave no half bake.
        clear_bake()
        for holder in holders.values():
            if holder.name in bpy.data.objects:
                _remove_holder(holder)
        raise
    return stats


def _install(
    exported: ExportedScene,
    holders: dict[str, bpy.types.Object],
    ng: bpy.types.GeometryNodeTree,
    display: bool,
    stats: BakeBackStats,
) -> None:
    """Wire each holder to its object: placeholder attribute, modifier, record."""
    ids = {name: _socket_id(ng, name) for name in (_IN_HOLDER, _IN_START, _IN_COUNT, _IN_CORNERS, _IN_DISPLAY)}
    for name, holder in holders.items():
        ob = bpy.data.objects[name]
        me = ob.data
        loops = len(holder.data.vertices) // exported.frame_count
        record: dict[str, object] = {"modifier": MODIFIER_NAME, "placeholder": False}
        colors = me.color_attributes
        record["prev_active"] = colors.active_color_name or ""
        record["prev_render"] = (
            colors[colors.render_color_index].name if 0 <= colors.render_color_index < len(colors) else ""
        )
        if ATTR not in me.attributes:
            colors.new(ATTR, "FLOAT_COLOR", "CORNER")
            record["placeholder"] = True
        colors.active_color_name = ATTR
        colors.render_color_index = colors.active_color_index
        mod = ob.modifiers.new(MODIFIER_NAME, "NODES")
        mod.node_group = ng
        mod[ids[_IN_HOLDER]] = holder
        mod[ids[_IN_START]] = int(exported.frame_start)
        mod[ids[_IN_COUNT]] = int(exported.frame_count)
        mod[ids[_IN_CORNERS]] = int(loops)
        mod[ids[_IN_DISPLAY]] = bool(display)
        record["modifier"] = mod.name
        record["frame_start"] = int(exported.frame_start)
        record["frame_count"] = int(exported.frame_count)
        ob[RECORD] = record
        stats.objects += 1


def set_display(display: bool) -> None:
    """Switch every baked object between its own materials and the display-radiosity material."""
    for ob in baked_objects():
        mod = _modifier(ob)
        if mod is None or mod.node_group is None:
            continue
        key = _socket_id(mod.node_group, _IN_DISPLAY)
        if bool(mod[key]) != display:
            mod[key] = display
            ob.update_tag()


def clear_bake(keep_shared: bool = False, keep_holders: set[bpy.types.Object] | None = None) -> int:
    """Remove everything a bake added; returns the number of objects cleared.

    With ``keep_shared`` the shared node group and display material stay, and ``keep_holders``
    are not swept as orphans (both used by a re-bake that has already written its frames).
    """
    keep = {h.name for h in keep_holders} if keep_holders else set()
    cleared = 0
    from . import lightmaps

    # A re-bake (keep_shared) keeps the lightmap UV maps it is about to reuse.
    lightmaps.clear_lightmaps(remove_uv=not keep_shared)
    for ob in baked_objects():
        rec = ob[RECORD]
        mod = _modifier(ob)
        holder = None
        if mod is not None:
            if mod.node_group is not None:
                try:
                    holder = mod[_socket_id(mod.node_group, _IN_HOLDER)]
                except KeyError:
                    holder = None
            ob.modifiers.remove(mod)
        if holder is not None and holder.get(TAG):
            _remove_holder(holder)
        me = ob.data
        if me is not None and hasattr(me, "color_attributes"):
            colors = me.color_attributes
            if rec.get("placeholder") and ATTR in colors:
                colors.remove(colors[ATTR])
            prev_active, prev_render = rec.get("prev_active", ""), rec.get("prev_render", "")
            if prev_render and prev_render in colors:
                colors.render_color_index = colors.find(prev_render)
            if prev_active and prev_active in colors:
                colors.active_color_name = prev_active
        del ob[RECORD]
        cleared += 1
    # Holders whose objects were deleted by the user.
    for holder in [o for o in bpy.data.objects if o.get(TAG) and o.users == 0 and o.name not in keep]:
        _remove_holder(holder)
    for me in [m for m in bpy.data.meshes if m.get(TAG) and m.users == 0]:
        bpy.data.meshes.remove(me)
    if not keep_shared:
        for ng in [g for g in bpy.data.node_groups if g.get(TAG)]:
            bpy.data.node_groups.remove(ng)
        for mat in [m for m in bpy.data.materials if m.get(TAG)]:
            bpy.data.materials.remove(mat)
    return cleared
