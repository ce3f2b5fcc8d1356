"""Differences between the Blender versions the add-on supports: 4.2 LTS, 4.5 LTS and 5.0.

Every version-dependent call of the add-on (and of its tests) goes through this module, so
the list of differences is this file.  Each check tests for the feature itself (an RNA
property, a node type, an enum item), not for a version number, so a point release that adds
or removes a feature is handled by what it has.  Measured with the PyPI ``bpy`` 4.2.23, 4.5.17
and 5.0.1 (``scripts/test_blender_versions.sh``):

============================================  =====  =====  =====
feature                                         4.2    4.5    5.0
============================================  =====  =====  =====
``PATH_SUPPORTS_BLEND_RELATIVE`` path option    no     yes    yes
Integer Math node (exact playback indices)      no     yes    yes
new materials and worlds have a node tree       no     no     yes
``use_nodes`` deprecated (nodes always used)    no     no     yes
layered Actions (slots, channelbags)            no     yes    yes
``Action.fcurves`` (legacy, removed in 5.0)     yes    yes    no
light ``exposure``, ``use_temperature``         no     yes    yes
area light ``normalize``                        no     yes    yes
EEVEE's engine identifier                       NEXT   NEXT   EEVEE
============================================  =====  =====  =====

Light shadows: ``Light.use_shadow`` (Cycles' and EEVEE's *Cast Shadow* in 4.x and 5.0); a
Blender with only the older ``light.cycles.cast_shadow`` is read through that.  Per-object ray
visibility (``visible_diffuse``, ``visible_shadow``) and ``is_holdout`` are Object properties in
every supported version; they are read with a default so that a Blender without one behaves as
if the ray type were visible.  (These, and the object types below, were checked in 5.0.1 only.)
"""

from __future__ import annotations

from collections.abc import Iterable

import bpy

__all__ = [
    "PLAYBACK_FLOAT_LIMIT",
    "action_fcurves",
    "UNREPRESENTABLE_TYPES",
    "area_light_normalized",
    "eevee_engine",
    "has_integer_math",
    "light_casts_shadow",
    "light_linked",
    "light_exposure",
    "light_temperature_color",
    "node_tree",
    "path_options",
    "playback_value_limit",
    "ray_visible",
    "unrepresentable_kind",
    "world_uses_nodes",
]

#: Without the Integer Math node the playback index frame · corners + corner is computed in
#: float32, which holds every integer only below 2^24.
PLAYBACK_FLOAT_LIMIT = 1 << 24


def path_options() -> set[str]:
    """``options`` of a file or folder StringProperty that may hold ``//`` (blend-relative) paths.

    ``PATH_SUPPORTS_BLEND_RELATIVE`` (4.5+) tells Blender the path may be relative; Blender 4.2
    does not know the option and refuses to register the property, and treats every path
    property as possibly relative anyway.
    """
    if "is_path_supports_blend_relative" in bpy.types.StringProperty.bl_rna.properties:
        return {"PATH_SUPPORTS_BLEND_RELATIVE"}
    return set()


def has_integer_math() -> bool:
    """True if Geometry Nodes has the Integer Math node (4.5 and 5.0 have it, 4.2 does not)."""
    return hasattr(bpy.types, "FunctionNodeIntegerMath")


def playback_value_limit() -> int | None:
    """Largest frames × corners one baked object may have, or None for no limit.

    The playback node group reads value ``frame · corners + corner`` of the object's holder; in
    a Blender without integer node maths that index is a float32 and is exact only below 2^24.
    """
    return None if has_integer_math() else PLAYBACK_FLOAT_LIMIT


def node_tree(idb: bpy.types.Material | bpy.types.World) -> bpy.types.NodeTree:
    """The node tree of a material or world, created if it has none.

    Before 5.0, new materials and worlds have no node tree until ``use_nodes`` is set; 5.0
    creates them with one and deprecates ``use_nodes`` (it warns), so it is set only when needed.
    """
    nt = idb.node_tree
    if nt is None:
        idb.use_nodes = True
        nt = idb.node_tree
    return nt


def world_uses_nodes(world: bpy.types.World) -> bool:
    """Whether the world renders with its node tree (else with its flat ``color``).

    Before 5.0 a world without ``use_nodes`` renders ``world.color`` even if it has a node
    tree; 5.0 deprecates ``use_nodes`` (reading it warns) and always uses the node tree.
    """
    if world.node_tree is None:
        return False
    prop = bpy.types.World.bl_rna.properties.get("use_nodes")
    if prop is None or getattr(prop, "is_deprecated", False):
        return True
    return bool(world.use_nodes)


def action_fcurves(anim_data: bpy.types.AnimData | None) -> Iterable[bpy.types.FCurve]:
    """The F-curves that animate the owner of ``anim_data`` (empty if it has no action).

    With layered Actions (4.4+) they live in the channelbag of the assigned slot (5.0 removed
    ``Action.fcurves``); before, in ``Action.fcurves``.
    """
    if anim_data is None or anim_data.action is None:
        return ()
    action = anim_data.action
    slot = getattr(anim_data, "action_slot", None)
    if slot is not None or not hasattr(action, "fcurves"):
        from bpy_extras import anim_utils

        channelbag = anim_utils.action_get_channelbag_for_slot(action, slot)
        return tuple(channelbag.fcurves) if channelbag is not None else ()
    return tuple(action.fcurves)


def light_exposure(light: bpy.types.Light) -> float:
    """The light's exposure in stops (a light without the setting, as in 4.2, has none)."""
    return float(getattr(light, "exposure", 0.0))


def light_temperature_color(light: bpy.types.Light) -> tuple[float, float, float] | None:
    """The RGB factor of the light's colour temperature, or None when it uses none (or, as in
    4.2, has no temperature setting)."""
    if getattr(light, "use_temperature", False):
        r, g, b = light.temperature_color[:3]
        return (r, g, b)
    return None


def area_light_normalized(light: bpy.types.AreaLight) -> bool:
    """Whether the area light's power is spread over its area (``normalize``, 4.5+).

    Before the option existed, area lights always behaved as normalized: the power is the
    total emitted, whatever the size.
    """
    return bool(getattr(light, "normalize", True))


def eevee_engine() -> str:
    """Render engine identifier of EEVEE: ``BLENDER_EEVEE_NEXT`` in 4.2–4.5, ``BLENDER_EEVEE`` in 5.0."""
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"


#: Object types the bake cannot represent, and what to call them in a warning.  Grease pencil
#: objects are ``GPENCIL`` up to 4.2 and ``GREASEPENCIL`` (version 3) from 4.3 on.
UNREPRESENTABLE_TYPES: dict[str, str] = {
    "VOLUME": "volume",
    "POINTCLOUD": "point cloud",
    "CURVES": "hair curves",
    "GPENCIL": "grease pencil",
    "GREASEPENCIL": "grease pencil",
}


def unrepresentable_kind(object_type: str) -> str | None:
    """What to call an object of ``object_type`` that the bake cannot represent, else None."""
    return UNREPRESENTABLE_TYPES.get(object_type)


def light_casts_shadow(light: bpy.types.Light) -> bool:
    """Whether the light casts shadows in Blender (``use_shadow``; ``cycles.cast_shadow`` in a
    Blender that has only that)."""
    if hasattr(light, "use_shadow"):
        return bool(light.use_shadow)
    cycles = getattr(light, "cycles", None)
    return bool(getattr(cycles, "cast_shadow", True))


def ray_visible(ob: bpy.types.Object, ray: str) -> bool:
    """Whether ``ob`` is visible to ``ray`` rays (``"diffuse"``, ``"shadow"``, …: the Object's
    ``visible_<ray>``); True when the property does not exist."""
    return bool(getattr(ob, f"visible_{ray}", True))


def light_linked(ob: bpy.types.Object) -> bool:
    """Whether the object uses light or shadow linking (``light_linking``, 4.0+: a receiver or
    blocker collection is set)."""
    link = getattr(ob, "light_linking", None)
    return link is not None and (link.receiver_collection is not None or link.blocker_collection is not None)
