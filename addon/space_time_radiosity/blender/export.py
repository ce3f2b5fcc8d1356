"""Blender scene → :class:`~..core.scene.ExportedScene` (plain numpy arrays).

Meshes are taken from the evaluated depsgraph in object space (triangles and quads kept,
n-gons replaced by their loop triangles), their motion as ``world_from_object`` per frame
(row-major 4×4), materials per face, and lights per frame in the solver's units
(``core.units``).  Bulk data goes through ``foreach_get`` into numpy buffers; the only Python
loops are over objects, instances, lights and frames.  The current frame is restored afterwards.

What takes part (nothing renderable is left out silently; every case below is warned about,
naming the objects):

* mesh objects (after their modifiers) are solved and receive the bake;
* curve (with geometry), text, surface and metaball objects are exported through their
  evaluated mesh (``to_mesh``): they occlude and reflect, but cannot hold a per-corner bake;
* instances (``depsgraph.object_instances``: collection instances, Geometry Nodes instances,
  particles) occlude and reflect with their per-frame world matrices, identified across frames
  by parent, instanced object and ``persistent_id``; they share their data, so they are not
  baked back; one not present at every baked frame is left out.  Their geometry is read at the
  first baked frame, and instances sharing one evaluated mesh share its arrays;
* volumes, point clouds, hair curves and grease pencil cannot be represented and are left out.

Geometry is rigid: every object is exported in its pose at the *current* frame (the frame the
bake is started at) and moved by its transforms.  Objects that can deform (shape keys,
modifiers, an armature, cloth, soft body, Geometry Nodes) are compared, at every baked frame,
with that pose (tolerance :data:`DEFORM_TOLERANCE` × the diagonal of their object-space
bounding box); one that deforms or changes its vertex count is warned about with its frames.

Nothing here writes to Blender data.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import units
from ..core.mesh import build_face_layout
from ..core.scene import ExportedLight, ExportedMesh, ExportedScene, ExportError
from ..core import sides
from ..core.settings import BakeSettings
from . import bake_back, compat, materials
from .environment import check_light_sources, read_world
from .lights import area_light_emitter, light_colour, light_detail_warnings, light_direction

__all__ = ["SceneObjects", "export_scene", "participating_objects", "select_objects"]

#: Object types exported through their evaluated mesh: they occlude and reflect, but a
#: per-corner colour bake cannot be stored on them.
CONVERTED_TYPES = {"CURVE": "curve", "FONT": "text", "SURFACE": "surface", "META": "metaball"}
#: A vertex that moves by more than this fraction of its object's bounding-box diagonal (object
#: space) from the exported pose makes the object deforming.
DEFORM_TOLERANCE = 1e-4
#: At most this many names are listed in one warning.
MAX_NAMES = 8


# ------------------------------------------------------------------------------------------------
# Object selection
# ------------------------------------------------------------------------------------------------


def _is_visible(ob: bpy.types.Object, view_layer: bpy.types.ViewLayer) -> bool:
    return bool(ob.visible_get(view_layer=view_layer)) and not ob.hide_render


def _renders_itself(ob: bpy.types.Object) -> bool:
    """False for an object a render does not draw itself: an instancer whose *Show Instancer
    for Render* is off (particle emitters, vertex/face instancers), and the child of a vertex or
    face instancer (Blender shows only its instances)."""
    if ob.is_instancer and not ob.show_instancer_for_render:
        return False
    parent = ob.parent
    return not (parent is not None and parent.instance_type in {"VERTS", "FACES"})


@dataclass
class SceneObjects:
    """The objects of the view layer (or collection) the bake reads, by role.

    Attributes:
        meshes: mesh objects: solved and baked.
        converted: curve, text, surface and metaball objects: solved through their evaluated
            mesh, not baked.
        unrepresentable: volumes, point clouds, hair curves, grease pencil: left out.
        not_rendered: mesh objects a render does not draw (``_renders_itself``): left out.
        lights: visible lights (diffuse visibility not yet considered).
        instancers: names of every visible candidate, whose instances take part.
    """

    meshes: list[bpy.types.Object] = field(default_factory=list)
    converted: list[bpy.types.Object] = field(default_factory=list)
    unrepresentable: list[bpy.types.Object] = field(default_factory=list)
    not_rendered: list[bpy.types.Object] = field(default_factory=list)
    lights: list[bpy.types.Object] = field(default_factory=list)
    instancers: set[str] = field(default_factory=set)


def select_objects(
    scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, collection_name: str | None
) -> SceneObjects:
    """Every visible, renderable object of the view layer, or only those of the named
    collection (and its children), by role; lights are every visible light of the view layer."""
    if collection_name is not None:
        if not collection_name:
            raise ExportError("Objects is set to Collection, but no collection is chosen")
        coll = bpy.data.collections.get(collection_name)
        if coll is None:
            raise ExportError(f"collection '{collection_name}' does not exist")
        candidates: Iterable[bpy.types.Object] = coll.all_objects
    else:
        candidates = scene.objects
    sel = SceneObjects()
    for ob in candidates:
        if not _is_visible(ob, view_layer):
            continue
        sel.instancers.add(ob.name)
        if ob.type == "MESH":
            (sel.meshes if _renders_itself(ob) else sel.not_rendered).append(ob)
        elif ob.type in CONVERTED_TYPES:
            sel.converted.append(ob)
        elif compat.unrepresentable_kind(ob.type) is not None:
            sel.unrepresentable.append(ob)
    sel.lights = [ob for ob in scene.objects if ob.type == "LIGHT" and _is_visible(ob, view_layer)]
    for ob in sel.meshes:
        # The result is written onto the object and its mesh, so both must be editable.
        if ob.library is not None or (ob.data is not None and ob.data.library is not None):
            raise ExportError(f"object '{ob.name}' is linked from a library and cannot receive the bake")
    for group in (sel.meshes, sel.converted, sel.unrepresentable, sel.not_rendered, sel.lights):
        group.sort(key=lambda o: o.name)
    return sel


def participating_objects(
    scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, collection_name: str | None
) -> tuple[list[bpy.types.Object], list[bpy.types.Object]]:
    """Mesh objects that receive the bake and lights that take part in it.

    Meshes are every visible, renderable mesh object of the view layer, or only those of the
    named collection (and its children).  Lights are every visible light of the view layer.
    The other geometry that takes part is in :func:`select_objects`.
    """
    sel = select_objects(scene, view_layer, collection_name)
    return sel.meshes, sel.lights


def _listing(items: Iterable[str]) -> str:
    """a, b, … (at most :data:`MAX_NAMES`, then how many more)."""
    items = list(items)
    shown = ", ".join(items[:MAX_NAMES])
    return shown if len(items) <= MAX_NAMES else f"{shown} and {len(items) - MAX_NAMES} more"


def _names(names: Iterable[str]) -> str:
    """'a', 'b', … (at most :data:`MAX_NAMES`, then how many more)."""
    return _listing(f"'{n}'" for n in names)


def _frames(a: int, b: int) -> str:
    return f"frame {a}" if a == b else f"frames {a}–{b}"


# ------------------------------------------------------------------------------------------------
# Meshes
# ------------------------------------------------------------------------------------------------


def _read(collection: bpy.types.bpy_prop_collection, attr: str, count: int, dtype: type, width: int = 1) -> np.ndarray:
    buf = np.empty(count * width, dtype=dtype)
    if count:
        collection.foreach_get(attr, buf)
    return buf if width == 1 else buf.reshape(count, width)


def _export_mesh(
    ob: bpy.types.Object,
    depsgraph: bpy.types.Depsgraph,
    warnings: list[str],
    evaluated: bpy.types.Object | None = None,
) -> tuple[ExportedMesh, materials.ObjectMaterials] | None:
    """Object-space geometry of one evaluated object and what its materials need (``None``
    for one without faces); ``evaluated`` is the evaluated object to read (an instance's),
    else ``ob``'s."""
    ob_eval = ob.evaluated_get(depsgraph) if evaluated is None else evaluated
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

    # Materials as the user set them (slots resolved on the original object: object- or
    # data-linked), not the overrides of the Lightmaps mode; evaluated per face and frame by
    # ``materials.MaterialTracker`` once every mesh is read.
    from . import lightmaps

    mats = materials.ObjectMaterials(
        name=ob.name,
        ob_eval=ob_eval,
        slots=lightmaps.original_materials(ob),
        material_index=material_index,
        face_polygons=layout.face_polygons,
    )
    nf = len(layout.face_sizes)
    mesh = ExportedMesh(
        name=ob.name,
        vertices=co,
        face_sizes=layout.face_sizes,
        face_indices=layout.face_indices,
        reflectance=np.zeros((nf, 3)),
        emission=np.zeros((nf, 3)),
        world_from_object=np.zeros((0, 4, 4)),
        layout=layout,
        # Which sides receive and emit is decided for the whole scene (core.sides).
    )
    return mesh, mats


# ------------------------------------------------------------------------------------------------
# The whole scene
# ------------------------------------------------------------------------------------------------


def bytes_per_frame(context: bpy.types.Context, settings: BakeSettings) -> int:
    """Bytes the export and the bake-back hold per baked frame, at least: a transform per scene
    object and instance (row-major float64, and the copies per mesh), the light tracks, and per mesh corner
    the solution's copy, the loop values and the holder mesh (RGB float32, one float64 pass)."""
    scene = context.scene
    objects = len(scene.objects)
    corners = 0
    for ob in participating_objects(scene, context.view_layer, settings.collection)[0]:
        me = ob.data
        corners += len(me.loops) if me is not None else 0
    lights = sum(1 for ob in scene.objects if ob.type == "LIGHT")
    # Instances (at the current frame): a transform each, sampled and copied.
    instances = sum(1 for inst in context.evaluated_depsgraph_get().object_instances if inst.is_instance)
    return (objects + instances) * 2 * 128 + lights * 10 * 8 + corners * (12 + 24 + 12 + 12)


def _is_bake_modifier(mod: bpy.types.Modifier) -> bool:
    """The playback modifier a previous bake added (it only stores colours)."""
    return mod.type == "NODES" and mod.node_group is not None and bool(mod.node_group.get(bake_back.TAG))


def _can_deform(ob: bpy.types.Object) -> bool:
    """Whether ``ob``'s evaluated shape may change over frames: shape keys, a modifier (cloth,
    soft body, armature, Geometry Nodes, hooks, …; the bake's own playback modifier aside), an
    armature parent, animated object data, or a metaball (its family's elements move it)."""
    if ob.type == "META":
        return True
    if any(not _is_bake_modifier(mod) for mod in ob.modifiers):
        return True
    data = ob.data
    keys = getattr(data, "shape_keys", None)
    if keys is not None and len(keys.key_blocks) > 1:
        return True
    if ob.parent is not None and ob.parent_type == "ARMATURE":
        return True
    return data is not None and data.animation_data is not None


def _evaluated_positions(ob: bpy.types.Object, depsgraph: bpy.types.Depsgraph) -> np.ndarray:
    """(V, 3) float32 object-space vertex positions of ``ob``'s evaluated mesh."""
    ob_eval = ob.evaluated_get(depsgraph)
    if ob.type == "MESH":
        me = ob_eval.data
        return _read(me.vertices, "co", len(me.vertices), np.float32, 3)
    me = ob_eval.to_mesh()
    try:
        return _read(me.vertices, "co", len(me.vertices), np.float32, 3)
    finally:
        ob_eval.to_mesh_clear()


class _DeformCheck:
    """Per frame, compares deformable objects' evaluated vertices with the exported pose."""

    def __init__(self, pairs: Sequence[tuple[bpy.types.Object, ExportedMesh]], pose_frame: int) -> None:
        self.pose_frame = pose_frame
        self.items: list[tuple[bpy.types.Object, np.ndarray, float]] = []
        for ob, mesh in pairs:
            if not _can_deform(ob):
                continue
            ref = np.asarray(mesh.vertices, dtype=np.float32)
            diag = float(np.linalg.norm(ref.max(axis=0) - ref.min(axis=0))) if len(ref) else 0.0
            self.items.append((ob, ref, DEFORM_TOLERANCE * diag))
        self.moved: dict[str, list[int]] = {}
        self.counts: dict[str, list[tuple[int, int]]] = {}

    def sample(self, depsgraph: bpy.types.Depsgraph, frame: int) -> None:
        for ob, ref, tol in self.items:
            co = _evaluated_positions(ob, depsgraph)
            if co.shape != ref.shape:
                self.counts.setdefault(ob.name, []).append((frame, len(co)))
            elif len(co) and float(np.abs(co - ref).max()) > tol:
                self.moved.setdefault(ob.name, []).append(frame)

    def warnings(self) -> list[str]:
        out = []
        c = self.pose_frame
        for ob, ref, _ in self.items:
            if ob.name in self.counts:
                frames = self.counts[ob.name]
                f, nv = frames[0]
                out.append(
                    f"'{ob.name}' changes its vertex count over {_frames(frames[0][0], frames[-1][0])} "
                    f"({len(ref)} at frame {c}, {nv} at frame {f}): baked rigid in its pose at frame {c}"
                )
            elif ob.name in self.moved:
                frames_moved = self.moved[ob.name]
                out.append(
                    f"'{ob.name}' deforms over {_frames(frames_moved[0], frames_moved[-1])}: "
                    f"baked rigid in its pose at frame {c}"
                )
        return out


#: (parent name, instanced object name, persistent_id): one instance across frames.
_InstanceKey = tuple[str, str, tuple[int, ...]]


class _Instances:
    """Instances of the depsgraph (collection instances, Geometry Nodes instances, particles),
    sampled per frame: geometry at the first baked frame (one export per evaluated mesh),
    world matrices at every frame."""

    def __init__(self, parents: set[str], own_geometry: set[str], frame_count: int, frame_start: int) -> None:
        self.parents = parents  # visible candidates: their instances take part
        self.own_geometry = own_geometry  # objects whose own evaluated mesh comes as an instance
        self.n = frame_count
        self.frame_start = frame_start
        self.mesh: dict[_InstanceKey, ExportedMesh] = {}
        self.world: dict[_InstanceKey, np.ndarray] = {}
        self.present: dict[_InstanceKey, np.ndarray] = {}
        self.late: dict[_InstanceKey, int] = {}  # first frame of instances absent at the first
        self.unrepresentable: dict[str, set[str]] = {}  # parent → kinds
        self.lights: dict[str, set[str]] = {}  # parent → instanced light names
        self.kept_parents: set[str] = set()  # parents of the instances :meth:`meshes` returned

    def sample(self, k: int, depsgraph: bpy.types.Depsgraph, warnings: list[str]) -> None:
        shared: dict[tuple[int, str], ExportedMesh | None] = {}
        frame = self.frame_start + k
        for inst in depsgraph.object_instances:
            if not inst.is_instance:
                continue
            parent = inst.parent
            if parent is None or parent.name not in self.parents:
                continue
            obj = inst.object
            pname, oname = parent.name, obj.name
            if oname == pname and pname in self.own_geometry:
                continue  # the curve's or text's own mesh: exported with the object
            if obj.type != "MESH":
                kind = compat.unrepresentable_kind(obj.type)
                if kind is not None:
                    self.unrepresentable.setdefault(pname, set()).add(kind)
                elif obj.type == "LIGHT":
                    self.lights.setdefault(pname, set()).add(oname)
                # Curves, text, surfaces and metaballs come again as their evaluated mesh.
                continue
            key = (pname, oname, tuple(inst.persistent_id))
            if k > 0:
                if key in self.present:
                    self.present[key][k] = True
                    self.world[key][k] = np.array(inst.matrix_world)
                else:
                    self.late.setdefault(key, frame)
                continue
            data_key = (obj.data.as_pointer(), oname)
            if data_key not in shared:
                source = obj.original if obj.original is not None else obj
                try:
                    exported = _export_mesh(source, depsgraph, warnings, evaluated=obj)
                except Exception as exc:  # an unexpected mesh: report it with the names
                    raise ExportError(f"instance of '{oname}' from '{pname}' at frame {frame}: {exc}") from exc
                if exported is not None:
                    # Occluders only: their materials by the node walker at this frame.
                    mesh, mats = exported
                    mesh.reflectance, mesh.emission = materials.walker_faces(mats)
                shared[data_key] = None if exported is None else exported[0]
            template = shared[data_key]
            if template is None:
                continue  # no faces
            world = np.full((self.n, 4, 4), np.nan)
            world[0] = np.array(inst.matrix_world)
            present = np.zeros(self.n, dtype=bool)
            present[0] = True
            self.mesh[key], self.world[key], self.present[key] = template, world, present

    def meshes(self) -> list[ExportedMesh]:
        """One occluder-only solver object per instance present at every frame."""
        out = []
        number: dict[str, int] = {}
        for key, template in self.mesh.items():
            if not self.present[key].all():
                continue
            pname, oname, _ = key
            i = number[pname] = number.get(pname, -1) + 1
            self.kept_parents.add(pname)
            out.append(
                dataclasses.replace(
                    template,
                    name=f"{pname}/{oname}[{i}]",
                    world_from_object=np.ascontiguousarray(self.world[key]),
                    occluder_only=True,
                )
            )
        return out

    def warnings(self, kept: Sequence[ExportedMesh]) -> list[str]:
        out = []
        if kept:
            out.append(
                f"{len(kept)} instance(s) of {_names(sorted(self.kept_parents))} light and shadow the bake but cannot hold it "
                "(instances share their data): use Object › Apply › Make Instances Real to bake them"
            )
        gone = [(key, int(np.flatnonzero(~p)[0])) for key, p in self.present.items() if not p.all()]
        if gone or self.late:
            events = Counter(f"'{o}' of '{p}' (gone at frame {self.frame_start + k})" for (p, o, _), k in gone)
            events.update(f"'{o}' of '{p}' (appears at frame {f})" for (p, o, _), f in self.late.items())
            what = [f"{c} × {e}" if c > 1 else e for e, c in events.items()]
            out.append(
                f"{sum(events.values())} instance(s) are not present at every baked frame and are left out (they "
                f"neither occlude nor reflect): {_listing(what)}"
            )
        for pname, kinds in sorted(self.unrepresentable.items()):
            out.append(
                f"'{pname}' instances {', '.join(sorted(kinds))} geometry, which cannot be represented in the "
                "bake and is left out (it neither receives, occludes nor reflects light)"
            )
        for pname, lights in sorted(self.lights.items()):
            out.append(f"'{pname}' instances light(s) {_names(sorted(lights))}, which are not baked")
        return out


def _ray_visibility_warnings(obs: Iterable[bpy.types.Object]) -> list[str]:
    """Per-object ray visibility and holdout the solver does not follow (it has one kind of
    ray): each object still receives the bake, occludes and reflects."""
    no_shadow, no_diffuse, holdout = [], [], []
    for ob in obs:
        if not compat.ray_visible(ob, "shadow"):
            no_shadow.append(ob.name)
        if not compat.ray_visible(ob, "diffuse"):
            no_diffuse.append(ob.name)
        if getattr(ob, "is_holdout", False):
            holdout.append(ob.name)
    out = []
    if no_shadow:
        out.append(
            f"{_names(no_shadow)}: Ray Visibility › Shadow is off, so Cycles casts no shadow from it, "
            "but it casts shadows in the bake"
        )
    if no_diffuse:
        out.append(
            f"{_names(no_diffuse)}: Ray Visibility › Diffuse is off, so Cycles bounces no light off it, "
            "but in the bake it reflects and occludes light (it is still baked)"
        )
    if holdout:
        out.append(f"{_names(holdout)}: is a holdout (a hole in renders), but is baked as an ordinary surface")
    return out


def export_scene(context: bpy.types.Context, settings: BakeSettings) -> ExportedScene:
    """Export the participating objects of ``context.scene`` over the settings' frame range.

    Geometry is read at the current frame (instances at the first baked frame) and moved by
    its per-frame transforms; see the module's documentation for what takes part.  Raises
    :class:`ExportError` naming the object at fault.  The scene's current frame is restored
    before returning, whatever happens.
    """
    settings.validate()
    scene = context.scene
    view_layer = context.view_layer
    sel = select_objects(scene, view_layer, settings.collection)
    meshes_ob = sel.meshes
    if not meshes_ob:
        where = f"collection '{settings.collection}'" if settings.collection else "the view layer"
        raise ExportError(f"no visible mesh object in {where}")
    out = ExportedScene(frame_start=settings.frame_start, frame_count=settings.frame_count, fps=settings.fps)

    # Lights invisible to diffuse rays give no diffuse light in Cycles.
    lights_ob = [lob for lob in sel.lights if compat.ray_visible(lob, "diffuse")]
    for lob in sel.lights:
        if lob not in lights_ob:
            out.warnings.append(
                f"light '{lob.name}' is not baked: its Ray Visibility › Diffuse is off, so it gives no diffuse light"
            )

    depsgraph = context.evaluated_depsgraph_get()
    pose_frame = scene.frame_current
    faceless: list[str] = []
    object_materials: list[materials.ObjectMaterials] = []
    converted_faceless: list[str] = []
    exported_obs: list[tuple[bpy.types.Object, ExportedMesh]] = []
    for ob in meshes_ob + sel.converted:
        try:
            exported = _export_mesh(ob, depsgraph, out.warnings)
        except ExportError:
            raise
        except Exception as exc:  # an unexpected mesh: report it with the object's name
            raise ExportError(f"object '{ob.name}': {exc}") from exc
        if exported is None:
            if ob.type == "MESH":
                faceless.append(ob.name)
            elif ob.type != "META":  # a metaball family's surface is on its basis object only
                converted_faceless.append(ob.name)
        else:
            mesh, mats = exported
            mesh.occluder_only = ob.type != "MESH"
            out.meshes.append(mesh)
            object_materials.append(mats)
            exported_obs.append((ob, mesh))
    if not any(m.baked for m in out.meshes):
        names = ", ".join(f"'{n}'" for n in faceless)
        raise ExportError(f"no mesh object with faces takes part in the bake (without faces: {names})")

    tracker = materials.MaterialTracker(
        context, depsgraph, object_materials, settings.frame_start, settings.frame_count, out.warnings
    )

    # Sample transforms, light parameters, animated materials, instances and deformation per frame.
    all_obs = list(scene.objects)
    slot_of = {ob.name: i for i, ob in enumerate(all_obs)}
    n = settings.frame_count
    world = np.empty((n, len(all_obs), 4, 4), dtype=np.float64)
    buf = np.empty(16 * len(all_obs), dtype=np.float32)
    light_power = np.zeros((n, len(lights_ob)))
    light_tint = np.zeros((n, len(lights_ob), 3))
    own_geometry = {ob.name for ob in sel.converted + sel.unrepresentable}
    instances = _Instances(sel.instancers, own_geometry, n, settings.frame_start)
    deform = _DeformCheck(exported_obs, pose_frame)
    world_light = read_world(scene)
    world_colour = np.zeros((n, 3))
    world_strength = np.zeros(n)
    frame0, subframe0 = scene.frame_current, scene.frame_subframe
    try:
        for k in range(n):
            frame = settings.frame_start + k
            scene.frame_set(frame)
            scene.objects.foreach_get("matrix_world", buf)
            world[k] = buf.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major → row-major
            for j, lob in enumerate(lights_ob):
                light_power[k, j] = lob.data.energy
                light_tint[k, j] = light_colour(lob.data)
            tracker.sample(k)
            frame_graph = context.evaluated_depsgraph_get()
            instances.sample(k, frame_graph, out.warnings)
            deform.sample(frame_graph, frame)
            if world_light is not None and world_light.read is not None:
                world_colour[k], world_strength[k] = world_light.read()
    finally:
        scene.frame_set(frame0, subframe=subframe0)
    radiometry = tracker.finish()

    for m in out.meshes:
        m.world_from_object = np.ascontiguousarray(world[:, slot_of[m.name]])
    for m in out.meshes:
        face = radiometry[m.name]
        m.reflectance, m.emission, m.emission_scale = face.reflectance, face.emission, face.emission_scale
        m.shown_reflectance = face.shown
    instance_meshes = instances.meshes()
    out.meshes.extend(instance_meshes)

    # What takes part only partly, or not at all.
    faceless = [name for name in faceless if name not in instances.kept_parents]  # e.g. Geometry Nodes making only instances
    if faceless:
        out.warnings.append(f"skipped {len(faceless)} mesh object(s) without faces: {_names(faceless)}")
    if converted_faceless:
        out.warnings.append(
            f"skipped {len(converted_faceless)} object(s) without faces (a curve needs a bevel, extrusion or fill): "
            f"{_names(converted_faceless)}"
        )
    converted = [ob for ob, m in exported_obs if m.occluder_only]
    if converted:
        what = _listing(f"{CONVERTED_TYPES[ob.type]} '{ob.name}'" for ob in converted)
        if len(converted) == 1:
            out.warnings.append(
                f"{what} lights and shadows the bake but cannot hold it; convert it to a mesh to bake it"
            )
        else:
            out.warnings.append(
                f"{what} light and shadow the bake but cannot hold it; convert them to meshes to bake them"
            )
    unrepresentable = [f"{compat.unrepresentable_kind(ob.type)} '{ob.name}'" for ob in sel.unrepresentable]
    unrepresentable += [
        f"particle hair of '{ob.name}'"
        for ob in meshes_ob
        if any(ps.settings.render_type == "PATH" for ps in ob.particle_systems)
    ]
    if unrepresentable:
        out.warnings.append(
            f"{_listing(unrepresentable)}: cannot be represented in the bake and left out "
            "(neither receiving, occluding nor reflecting light)"
        )
    if sel.not_rendered:
        out.warnings.append(
            f"{_names(ob.name for ob in sel.not_rendered)}: not rendered by Blender (an instancer with Show "
            "Instancer for Render off, or the child of a vertex or face instancer), so left out"
        )
    out.warnings.extend(instances.warnings(instance_meshes))
    out.warnings.extend(deform.warnings())
    out.warnings.extend(_ray_visibility_warnings(ob for ob, _ in exported_obs))

    for j, lob in enumerate(lights_ob):
        light = lob.data
        m = world[:, slot_of[lob.name]]
        position = m[:, :3, 3].copy()
        power, tint = light_power[:, j], light_tint[:, j]
        out.warnings.extend(light_detail_warnings(lob))
        if light.type in {"SPOT", "SUN"}:
            direction = light_direction(lob.name, m, settings.frame_start)
        else:
            direction = np.zeros((n, 3))  # a point light has no direction
        if light.type in {"POINT", "SPOT"}:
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
                    radius=float(light.shadow_soft_size),
                )
            )
        elif light.type == "SUN":
            out.lights.append(
                ExportedLight(
                    lob.name, "SUN", position, direction, tint, np.array([units.sun_irradiance(p) for p in power])
                )
            )
        elif light.type == "AREA":
            out.meshes.append(area_light_emitter(lob, m, power, tint))
        else:
            out.warnings.append(f"light '{lob.name}' of type {light.type} is not supported and was skipped")

    world_colour = np.maximum(world_colour, 0.0)
    world_strength = np.maximum(world_strength, 0.0)
    if world_light is not None and ((world_colour * world_strength[:, None]) > 0.0).any():
        # A uniform sky: colour × strength is its radiance; no position or direction.
        out.lights.append(
            ExportedLight(world_light.name, "WORLD", np.zeros((n, 3)), np.zeros((n, 3)), world_colour, world_strength)
        )
    check_light_sources(scene, out, world_light)
    light_points = [lt.position[0] for lt in out.lights if lt.kind not in {"SUN", "WORLD"}]
    light_points += [_centre(m) for m in out.meshes if m.is_light]
    suns = any(lt.kind == "SUN" for lt in out.lights)
    # The world does not choose sides: it reaches the outside of a closed mesh, which a closed
    # object receives on already, and a closed room (normals in) keeps its inside.
    out.warnings.extend(
        sides.choose_sides(out.meshes, np.array(light_points).reshape(-1, 3), settings.surfaces, suns)
    )
    world = next((lt for lt in out.lights if lt.kind == "WORLD"), None)
    if world is not None:
        room = sides.enclosing_mesh(out.meshes)
        if room is not None:
            # Its 128 shadow rays per point would all be blocked.
            out.lights.remove(world)
            out.warnings.append(
                f"world '{world.name}' is not solved: every object is inside the closed '{room}', "
                "which receives light on its inside only, so no light from the world reaches them"
            )
    return out


def _centre(m: ExportedMesh) -> np.ndarray:
    w = m.world_from_object[0]
    return w[:3, :3] @ np.asarray(m.vertices, dtype=np.float64).mean(axis=0) + w[:3, 3]
