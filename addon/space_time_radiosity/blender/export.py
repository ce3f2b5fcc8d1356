"""Blender scene → :class:`~..core.scene.ExportedScene` (plain numpy arrays).

Meshes are taken from the evaluated depsgraph in object space (triangles and quads kept,
n-gons replaced by their loop triangles), their motion as ``world_from_object`` per frame
(row-major 4×4), materials per face, and lights per frame in the solver's units
(``core.units``).  Bulk data goes through ``foreach_get`` into numpy buffers; the only Python
loops are over objects, lights and frames.  The current frame is restored afterwards.

Nothing here writes to Blender data.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import units
from ..core.mesh import build_face_layout
from ..core.scene import ExportedLight, ExportedMesh, ExportedScene, ExportError
from ..core import sides
from ..core.settings import BakeSettings
from . import bake_back, compat

__all__ = ["export_scene", "material_radiometry", "participating_objects"]

#: Reflectance given to faces without a material (Blender's default grey).
DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
#: Upper bound on reflectance: the solver needs ρ < 1 to converge.
MAX_REFLECTANCE = 0.999
#: Segments of the polygon that stands in for a disk or ellipse area light.
DISK_SEGMENTS = 32


# ------------------------------------------------------------------------------------------------
# Object selection
# ------------------------------------------------------------------------------------------------


def _is_visible(ob: bpy.types.Object, view_layer: bpy.types.ViewLayer) -> bool:
    return bool(ob.visible_get(view_layer=view_layer)) and not ob.hide_render


def participating_objects(
    scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, collection_name: str | None
) -> tuple[list[bpy.types.Object], list[bpy.types.Object]]:
    """Mesh objects and lights that take part in the bake.

    Meshes are every visible, renderable mesh object of the view layer, or only those of the
    named collection (and its children).  Lights are every visible light of the view layer.
    """
    if collection_name is not None:
        if not collection_name:
            raise ExportError("Objects is set to Collection, but no collection is chosen")
        coll = bpy.data.collections.get(collection_name)
        if coll is None:
            raise ExportError(f"collection '{collection_name}' does not exist")
        candidates: Iterable[bpy.types.Object] = coll.all_objects
    else:
        candidates = scene.objects
    meshes = [ob for ob in candidates if ob.type == "MESH" and _is_visible(ob, view_layer)]
    lights = [ob for ob in scene.objects if ob.type == "LIGHT" and _is_visible(ob, view_layer)]
    for ob in meshes:
        # The result is written onto the object and its mesh, so both must be editable.
        if ob.library is not None or (ob.data is not None and ob.data.library is not None):
            raise ExportError(f"object '{ob.name}' is linked from a library and cannot receive the bake")
    meshes.sort(key=lambda o: o.name)
    lights.sort(key=lambda o: o.name)
    return meshes, lights


# ------------------------------------------------------------------------------------------------
# Materials
# ------------------------------------------------------------------------------------------------


def _socket_color(
    socket: bpy.types.NodeSocket, fallback: Sequence[float], warnings: list[str], what: str
) -> np.ndarray:
    """Constant colour of a shader input; an RGB node is followed, anything else falls back."""
    if socket.is_linked:
        src = socket.links[0].from_node
        if src.bl_idname == "ShaderNodeRGB":
            return np.array(src.outputs[0].default_value[:3], dtype=np.float64)
        warnings.append(f"{what}: '{socket.name}' is driven by a {src.bl_idname}; using a constant colour")
        return np.array(fallback[:3], dtype=np.float64)
    return np.array(socket.default_value[:3], dtype=np.float64)


def _socket_value(socket: bpy.types.NodeSocket) -> float:
    return 0.0 if socket.is_linked else float(socket.default_value)


def material_radiometry(
    mat: bpy.types.Material | None, warnings: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse reflectance (clamped to [0, 0.999]) and emitted radiance of a material.

    Principled BSDF: Base Color and Emission Color × Emission Strength; Diffuse BSDF: Color;
    Emission: Color × Strength with zero reflectance.  Anything else uses the viewport colour.
    """
    warn = warnings if warnings is not None else []
    if mat is None:
        return np.array(DEFAULT_REFLECTANCE), np.zeros(3)
    rho = np.array(mat.diffuse_color[:3], dtype=np.float64)
    emit = np.zeros(3)
    nt = mat.node_tree
    shader = None
    if nt is not None:
        out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
        if out is not None and out.inputs["Surface"].is_linked:
            shader = out.inputs["Surface"].links[0].from_node
    what = f"material '{mat.name}'"
    if shader is None:
        pass
    elif shader.bl_idname == "ShaderNodeBsdfPrincipled":
        rho = _socket_color(shader.inputs["Base Color"], mat.diffuse_color, warn, what)
        emit = _socket_color(shader.inputs["Emission Color"], (0.0, 0.0, 0.0), warn, what) * _socket_value(
            shader.inputs["Emission Strength"]
        )
    elif shader.bl_idname == "ShaderNodeBsdfDiffuse":
        rho = _socket_color(shader.inputs["Color"], mat.diffuse_color, warn, what)
    elif shader.bl_idname == "ShaderNodeEmission":
        rho = np.zeros(3)
        emit = _socket_color(shader.inputs["Color"], (1.0, 1.0, 1.0), warn, what) * _socket_value(
            shader.inputs["Strength"]
        )
    else:
        warn.append(f"{what}: shader {shader.bl_idname} is not supported; using its viewport colour")
    return np.clip(rho, 0.0, MAX_REFLECTANCE), np.maximum(emit, 0.0)


# ------------------------------------------------------------------------------------------------
# Meshes
# ------------------------------------------------------------------------------------------------


def _read(collection: bpy.types.bpy_prop_collection, attr: str, count: int, dtype: type, width: int = 1) -> np.ndarray:
    buf = np.empty(count * width, dtype=dtype)
    if count:
        collection.foreach_get(attr, buf)
    return buf if width == 1 else buf.reshape(count, width)


def _export_mesh(
    ob: bpy.types.Object, depsgraph: bpy.types.Depsgraph, warnings: list[str]
) -> ExportedMesh | None:
    """Object-space geometry and per-face materials of one evaluated mesh object (``None``
    for a mesh without faces)."""
    ob_eval = ob.evaluated_get(depsgraph)
    me = ob_eval.to_mesh()
    try:
        nv, nl, np_ = len(me.vertices), len(me.loops), len(me.polygons)
        if np_ == 0:
            return None
        co = _read(me.vertices, "co", nv, np.float32, 3).astype(np.float64)
        loop_vertices = _read(me.loops, "vertex_index", nl, np.int32)
        loop_start = _read(me.polygons, "loop_start", np_, np.int32)
        loop_total = _read(me.polygons, "loop_total", np_, np.int32)
        # The display-radiosity switch rewrites material indices in the evaluated mesh; the
        # playback modifier keeps the original ones in an attribute.
        mat_attr = me.attributes.get(bake_back.MATERIAL_INDEX_ATTR)
        if mat_attr is not None and mat_attr.domain == "FACE" and mat_attr.data_type == "INT":
            material_index = _read(mat_attr.data, "value", np_, np.int32)
        else:
            material_index = _read(me.polygons, "material_index", np_, np.int32)
        if (loop_total > 4).any():
            me.calc_loop_triangles()
            nt = len(me.loop_triangles)
            tri_loops = _read(me.loop_triangles, "loops", nt, np.int32, 3)
            tri_polys = _read(me.loop_triangles, "polygon_index", nt, np.int32)
        else:
            tri_loops = np.zeros((0, 3), np.int32)
            tri_polys = np.zeros(0, np.int32)
    finally:
        ob_eval.to_mesh_clear()

    layout = build_face_layout(loop_vertices, loop_start, loop_total, tri_loops, tri_polys)

    # Per-slot radiometry (slots resolved on the original object: object- or data-linked),
    # from the user's materials, not the overrides of the Lightmaps mode.
    from . import lightmaps

    slots = lightmaps.original_materials(ob)
    table_rho = np.empty((max(len(slots), 1), 3))
    table_emit = np.empty((max(len(slots), 1), 3))
    if not slots:
        table_rho[0], table_emit[0] = material_radiometry(None)
    for i, mat in enumerate(slots):
        table_rho[i], table_emit[i] = material_radiometry(mat, warnings)
    face_slot = np.clip(material_index[layout.face_polygons], 0, len(table_rho) - 1)
    emission = table_emit[face_slot]
    return ExportedMesh(
        name=ob.name,
        vertices=co,
        face_sizes=layout.face_sizes,
        face_indices=layout.face_indices,
        reflectance=table_rho[face_slot],
        emission=emission,
        world_from_object=np.zeros((0, 4, 4)),
        layout=layout,
        # Which sides receive and emit is decided for the whole scene (core.sides).
    )


# ------------------------------------------------------------------------------------------------
# Lights
# ------------------------------------------------------------------------------------------------


def _light_tint(light: bpy.types.Light) -> np.ndarray:
    return units.light_tint(light.color[:3], compat.light_exposure(light), compat.light_temperature_color(light))


def _area_light_geometry(light: bpy.types.AreaLight) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local-space emitter polygon of an area light, facing −Z (Blender's emission side)."""
    sx = 0.5 * light.size
    sy = 0.5 * (light.size_y if light.shape in {"RECTANGLE", "ELLIPSE"} else light.size)
    if light.shape in {"SQUARE", "RECTANGLE"}:
        verts = np.array([[-sx, -sy, 0.0], [sx, -sy, 0.0], [sx, sy, 0.0], [-sx, sy, 0.0]])
        # Clockwise seen from +Z, so that the face normal is −Z.
        return verts, np.array([4], np.uint32), np.array([0, 3, 2, 1], np.uint32)
    a = np.linspace(0.0, 2.0 * math.pi, DISK_SEGMENTS, endpoint=False)
    ring = np.stack([sx * np.cos(a), sy * np.sin(a), np.zeros_like(a)], axis=1)
    verts = np.vstack([np.zeros((1, 3)), ring])
    i = np.arange(DISK_SEGMENTS)
    tris = np.stack([np.zeros_like(i), (i + 1) % DISK_SEGMENTS + 1, i + 1], axis=1)
    return verts, np.full(DISK_SEGMENTS, 3, np.uint32), tris.ravel().astype(np.uint32)


# ------------------------------------------------------------------------------------------------
# The whole scene
# ------------------------------------------------------------------------------------------------


def bytes_per_frame(context: bpy.types.Context, settings: BakeSettings) -> int:
    """Bytes the export and the bake-back hold per baked frame, at least: a transform per scene
    object (row-major float64, and the copies per mesh), the light tracks, and per mesh corner
    the solution's copy, the loop values and the holder mesh (RGB float32, one float64 pass)."""
    scene = context.scene
    objects = len(scene.objects)
    corners = 0
    for ob in participating_objects(scene, context.view_layer, settings.collection)[0]:
        me = ob.data
        corners += len(me.loops) if me is not None else 0
    lights = sum(1 for ob in scene.objects if ob.type == "LIGHT")
    return objects * 2 * 128 + lights * 10 * 8 + corners * (12 + 24 + 12 + 12)


def export_scene(context: bpy.types.Context, settings: BakeSettings) -> ExportedScene:
    """Export the participating objects of ``context.scene`` over the settings' frame range.

    Raises :class:`ExportError` naming the object at fault.  The scene's current frame is
    restored before returning, whatever happens.
    """
    settings.validate()
    scene = context.scene
    view_layer = context.view_layer
    meshes_ob, lights_ob = participating_objects(scene, view_layer, settings.collection)
    if not meshes_ob:
        where = f"collection '{settings.collection}'" if settings.collection else "the view layer"
        raise ExportError(f"no visible mesh object in {where}")
    out = ExportedScene(frame_start=settings.frame_start, frame_count=settings.frame_count, fps=settings.fps)

    depsgraph = context.evaluated_depsgraph_get()
    faceless: list[str] = []
    for ob in meshes_ob:
        try:
            mesh = _export_mesh(ob, depsgraph, out.warnings)
        except ExportError:
            raise
        except Exception as exc:  # an unexpected mesh: report it with the object's name
            raise ExportError(f"object '{ob.name}': {exc}") from exc
        if mesh is None:
            faceless.append(ob.name)
        else:
            out.meshes.append(mesh)
    if faceless:
        names = ", ".join(f"'{n}'" for n in faceless)
        if not out.meshes:
            raise ExportError(f"no mesh object with faces takes part in the bake (without faces: {names})")
        out.warnings.append(f"skipped {len(faceless)} mesh object(s) without faces: {names}")

    # Sample transforms and light parameters per frame.
    all_obs = list(scene.objects)
    slot_of = {ob.name: i for i, ob in enumerate(all_obs)}
    n = settings.frame_count
    world = np.empty((n, len(all_obs), 4, 4), dtype=np.float64)
    buf = np.empty(16 * len(all_obs), dtype=np.float32)
    light_power = np.zeros((n, len(lights_ob)))
    light_tint = np.zeros((n, len(lights_ob), 3))
    world_light = _world_light(scene)
    world_colour = np.zeros((n, 3))
    world_strength = np.zeros(n)
    frame0, subframe0 = scene.frame_current, scene.frame_subframe
    try:
        for k in range(n):
            scene.frame_set(settings.frame_start + k)
            scene.objects.foreach_get("matrix_world", buf)
            world[k] = buf.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major → row-major
            for j, lob in enumerate(lights_ob):
                light_power[k, j] = lob.data.energy
                light_tint[k, j] = _light_tint(lob.data)
            if world_light is not None and world_light.read is not None:
                world_colour[k], world_strength[k] = world_light.read()
    finally:
        scene.frame_set(frame0, subframe=subframe0)

    for m in out.meshes:
        m.world_from_object = np.ascontiguousarray(world[:, slot_of[m.name]])

    for j, lob in enumerate(lights_ob):
        light = lob.data
        m = world[:, slot_of[lob.name]]
        position = m[:, :3, 3].copy()
        power, tint = light_power[:, j], light_tint[:, j]
        if light.type in {"SPOT", "SUN"}:
            direction = _light_direction(lob.name, m, settings.frame_start)
        else:
            direction = np.zeros((n, 3))  # a point light has no direction
        if light.type in {"POINT", "SPOT"}:
            if light.shadow_soft_size > 0.0 and getattr(light, "use_soft_falloff", False):
                out.warnings.append(f"light '{lob.name}': soft falloff is ignored (treated as a point)")
            out.lights.append(
                ExportedLight(
                    name=lob.name,
                    kind=light.type,
                    position=position,
                    direction=direction,
                    color=tint,
                    intensity=power / (4.0 * math.pi),
                    cone_angle=float(getattr(light, "spot_size", 0.0)),
                    blend=float(getattr(light, "spot_blend", 0.0)),
                )
            )
        elif light.type == "SUN":
            out.lights.append(
                ExportedLight(
                    lob.name, "SUN", position, direction, tint, np.array([units.sun_irradiance(p) for p in power])
                )
            )
        elif light.type == "AREA":
            out.meshes.append(_area_light_emitter(lob, m, power, tint))
        else:
            out.warnings.append(f"light '{lob.name}' of type {light.type} is not supported and was skipped")

    world_colour = np.maximum(world_colour, 0.0)
    world_strength = np.maximum(world_strength, 0.0)
    if world_light is not None and ((world_colour * world_strength[:, None]) > 0.0).any():
        # A uniform sky: colour × strength is its radiance; no position or direction.
        out.lights.append(
            ExportedLight(world_light.name, "WORLD", np.zeros((n, 3)), np.zeros((n, 3)), world_colour, world_strength)
        )
    _check_light_sources(scene, out, world_light)
    light_points = [lt.position[0] for lt in out.lights if lt.kind not in {"SUN", "WORLD"}]
    light_points += [_centre(m) for m in out.meshes if m.is_light]
    suns = any(lt.kind == "SUN" for lt in out.lights)
    # The world does not choose sides: it reaches the outside of a closed mesh, which a closed
    # object receives on already, and a closed room (normals in) keeps its inside.
    out.warnings.extend(
        sides.choose_sides(out.meshes, np.array(light_points).reshape(-1, 3), settings.surfaces, suns)
    )
    _warn_two_sided_under_world(out)
    return out


def _centre(m: ExportedMesh) -> np.ndarray:
    w = m.world_from_object[0]
    return w[:3, :3] @ np.asarray(m.vertices, dtype=np.float64).mean(axis=0) + w[:3, 3]


def _light_direction(name: str, world: np.ndarray, frame_start: int) -> np.ndarray:
    """(N, 3) unit direction a spot or sun light points along: its local −Z axis.  Scaled to
    zero along Z, the axis is taken from X × Y (the orientation is still defined); scaled to
    zero along two axes it is not, and that frame is refused."""
    axis = -world[:, :3, 2]
    norm = np.linalg.norm(axis, axis=1)
    flat = ~(norm > 0.0)
    if flat.any():
        alt = -np.cross(world[:, :3, 0], world[:, :3, 1])
        axis = np.where(flat[:, None], alt, axis)
        norm = np.linalg.norm(axis, axis=1)
    bad = ~(norm > 0.0) | ~np.isfinite(norm)
    if bad.any():
        frame = frame_start + int(np.flatnonzero(bad)[0])
        raise ExportError(f"light '{name}' is scaled to zero at frame {frame}: the direction it points to is undefined")
    return axis / norm[:, None]


@dataclass
class _World:
    """The scene's world as a light: how to read its radiance at the current frame.

    ``read`` returns the background's linear colour and strength (their product is the sky's
    radiance, W·sr⁻¹·m⁻²) and is called once per frame, so keyframed values are followed;
    ``None`` when the world cannot be baked, ``reason`` saying why.  ``notes`` are said once.
    """

    name: str
    read: Callable[[], tuple[np.ndarray, float]] | None
    reason: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"world '{self.name}'"


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function undone (IEC 61966-2-1), elementwise."""
    return np.where(c <= 0.04045, c / 12.92, ((np.maximum(c, 0.0) + 0.055) / 1.055) ** 2.4)


def _image_mean(image: bpy.types.Image, projection: str) -> tuple[np.ndarray | None, str]:
    """Mean linear RGB of an environment image over the sphere, and a note on how it was read.

    Equirectangular rows are weighted by cos(latitude), the solid angle they cover; a mirror
    ball is averaged over its pixels.  Byte images in an sRGB colour space are linearised
    (``pixels`` gives their encoded values); float images and linear or non-colour spaces are
    taken as they are.  ``None`` when the image has no pixels.
    """
    w, h = int(image.size[0]), int(image.size[1])
    channels = int(image.channels)
    if w == 0 or h == 0 or channels < 3:
        return None, f"its image '{image.name}' has no pixels to read"
    buf = np.empty(w * h * channels, dtype=np.float32)
    image.pixels.foreach_get(buf)
    rgb = buf.reshape(h, w, channels)[:, :, :3].astype(np.float64)
    space = image.colorspace_settings.name
    note = ""
    if not image.is_float:
        if "sRGB" in space:
            rgb = _srgb_to_linear(rgb)
        elif not (space.startswith("Linear") or space == "Non-Color"):
            rgb = _srgb_to_linear(rgb)
            note = f", its colour space {space} decoded as sRGB"
    if projection == "EQUIRECTANGULAR":
        lat = math.pi * ((np.arange(h) + 0.5) / h - 0.5)
        weights = np.cos(lat)
        mean = (rgb.mean(axis=1) * weights[:, None]).sum(axis=0) / weights.sum()
    else:
        mean = rgb.reshape(-1, 3).mean(axis=0)
        note += f", its {projection.lower().replace('_', ' ')} pixels averaged without solid-angle weights"
    return np.maximum(mean, 0.0), note


def _world_light(scene: bpy.types.Scene) -> _World | None:
    """The scene's world as a light (``None`` without a world).

    Without nodes the world's flat ``color``; a Background node's Color × Strength (an RGB or
    Value node feeding them is followed); an Environment Texture feeding the colour gives the
    image's mean linear colour over the sphere (said in a note: the bake sees a uniform sky).
    Anything else (a Sky Texture, other nodes, another shader) is not baked.
    """
    world = scene.world
    if world is None:
        return None
    if not compat.world_uses_nodes(world):
        return _World(world.name, lambda: (np.array(world.color[:3], dtype=np.float64), 1.0))
    nt = world.node_tree
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    if out is None or not out.inputs["Surface"].is_linked:
        return _World(world.name, None, "its output has no surface shader")
    node = out.inputs["Surface"].links[0].from_node
    if node.bl_idname != "ShaderNodeBackground":
        return _World(world.name, None, f"its surface is a {node.bl_idname}, not a Background node")
    colour_in, strength_in = node.inputs["Color"], node.inputs["Strength"]
    notes: list[str] = []
    if strength_in.is_linked:
        src = strength_in.links[0].from_node
        if src.bl_idname != "ShaderNodeValue":
            return _World(world.name, None, f"its Strength is driven by a {src.bl_idname}")
        value_out = src.outputs[0]

        def strength() -> float:
            return float(value_out.default_value)
    else:

        def strength() -> float:
            return float(strength_in.default_value)

    if not colour_in.is_linked:
        return _World(world.name, lambda: (np.array(colour_in.default_value[:3], dtype=np.float64), strength()))
    src = colour_in.links[0].from_node
    if src.bl_idname == "ShaderNodeRGB":
        rgb_out = src.outputs[0]
        return _World(world.name, lambda: (np.array(rgb_out.default_value[:3], dtype=np.float64), strength()))
    if src.bl_idname == "ShaderNodeTexEnvironment":
        if src.image is None:
            return _World(world.name, None, "its Environment Texture has no image")
        mean, how = _image_mean(src.image, src.projection)
        if mean is None:
            return _World(world.name, None, how)
        notes.append(
            f"the world '{world.name}' is baked as a uniform sky of its image '{src.image.name}' averaged"
            f" (mean linear colour {np.round(mean, 4).tolist()}{how}): its light has no direction"
        )
        return _World(world.name, lambda: (mean.copy(), strength()), notes=notes)
    if src.bl_idname == "ShaderNodeTexSky":
        return _World(world.name, None, "a Sky Texture is not supported")
    return _World(world.name, None, f"its Color is driven by a {src.bl_idname}")


def _world_emits_now(world: _World, scene: bpy.types.Scene) -> bool:
    """Whether a world that cannot be baked looks as if it emits (for the messages)."""
    w = scene.world
    if w is None or not compat.world_uses_nodes(w):
        return False
    nt = w.node_tree
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    if out is None or not out.inputs["Surface"].is_linked:
        return False
    node = out.inputs["Surface"].links[0].from_node
    if node.bl_idname == "ShaderNodeBackground":
        colour_in, strength = node.inputs["Color"], node.inputs["Strength"]
        if not strength.is_linked and float(strength.default_value) <= 0.0:
            return False
        if not colour_in.is_linked and not (np.array(colour_in.default_value[:3]) > 0.0).any():
            return False
    return True


def _check_light_sources(scene: bpy.types.Scene, out: ExportedScene, world: _World | None) -> None:
    """Say what lights the bake when the world is part of it (the solver itself warns when
    nothing emits): a baked world is a light among the others; one that cannot be baked is
    named with the reason."""
    if world is None:
        return
    baked = any(lt.kind == "WORLD" for lt in out.lights)
    if world.read is not None and not baked:
        return  # a black world, or one of zero strength throughout
    if world.read is None and not _world_emits_now(world, scene):
        return
    lamps = any(
        lt.kind != "WORLD" and (np.asarray(lt.intensity) > 0.0).any() and (np.asarray(lt.color) > 0.0).any()
        for lt in out.lights
    )
    emitters = any(
        (np.asarray(m.emission) > 0.0).any() and (m.emission_scale is None or (np.asarray(m.emission_scale) > 0.0).any())
        for m in out.meshes
    )
    if baked:
        out.warnings.extend(world.notes)
        if not (lamps or emitters):
            out.warnings.append(
                f"the scene is lit only by the {world.label}, baked as a uniform sky: surfaces it cannot"
                " reach (the inside of a closed room) stay black"
            )
    elif lamps or emitters:
        out.warnings.append(
            f"the {world.label} is not baked ({world.reason}): only lamps and emissive materials light the bake"
        )
    else:
        out.warnings.append(
            f"the scene is lit only by the {world.label}, which is not baked ({world.reason}): the bake will be black"
        )


def _warn_two_sided_under_world(out: ExportedScene) -> None:
    """A two-sided surface's bake is what both its sides reflect, and the world lights both
    sides of an open surface: name them (at most five)."""
    if not any(lt.kind == "WORLD" for lt in out.lights):
        return
    names = [m.name for m in out.meshes if m.two_sided and not m.is_light]
    if names:
        shown = ", ".join(f"'{n}'" for n in names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        out.warnings.append(
            f"two-sided surfaces ({shown}) receive the world on both sides, and their bake is the sum of what"
            " both sides reflect: set Surfaces to One-sided if only their front should show it"
        )


def _area_light_emitter(lob: bpy.types.Object, world: np.ndarray, power: np.ndarray, tint: np.ndarray) -> ExportedMesh:
    """An area light as a one-sided emissive polygon with radiance P/(π·A) (notes §4.1)."""
    light = lob.data
    verts, sizes, idx = _area_light_geometry(light)
    scale_x = np.linalg.norm(world[:, :3, 0], axis=1)
    scale_y = np.linalg.norm(world[:, :3, 1], axis=1)
    area = np.array(
        [units.area_light_area(light.shape, light.size, light.size_y, sx, sy) for sx, sy in zip(scale_x, scale_y)]
    )
    normalized = compat.area_light_normalized(light)
    radiance = np.array([units.area_light_radiance(p, a, normalized) for p, a in zip(power, area)])
    rgb = tint * radiance[:, None]  # (N, 3) per frame
    lum = rgb.sum(axis=1)
    ref = int(np.argmax(lum))
    emission = rgb[ref]
    scale = None
    if not np.allclose(lum, lum[ref]):
        scale = lum / lum[ref] if lum[ref] > 0 else np.zeros_like(lum)
    nf = len(sizes)
    return ExportedMesh(
        name=lob.name,
        vertices=verts,
        face_sizes=sizes,
        face_indices=idx,
        reflectance=np.zeros((nf, 3)),
        emission=np.tile(emission, (nf, 1)),
        world_from_object=np.ascontiguousarray(world),
        emission_scale=scale,
        is_light=True,
    )
