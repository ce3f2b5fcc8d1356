"""What a material gives the solver: diffuse reflectance ρ and emitted radiance Lₑ, per face and
per frame, as Cycles renders them.

Two evaluators, each used where it is right:

* **The node walker** (:func:`evaluate`) follows the closures Cycles combines linearly —
  Principled, Diffuse, Emission, Add Shader, Mix Shader, reroutes — with constant inputs (or RGB
  and Value nodes).  It is cheap (no render), so it runs at every frame for the materials that
  are animated (:func:`is_animated`).  It is *exact* only when Cycles' diffuse colour is the
  node's colour: a Principled BSDF with its specular, coat, sheen and subsurface layers off, a
  Diffuse BSDF, an Emission.  A Principled BSDF with its default specular layer (IOR 1.5, level
  0.5) gives Cycles a diffuse colour of 0.96 × Base Color at roughness 0 and 0.963× at
  roughness 0.5 (measured: its dielectric layer takes energy from the diffuse one), which a
  walker cannot know without Cycles' tables.
* **Cycles itself** (:func:`bake_faces`) bakes the DIFFUSE COLOR and EMIT passes of every
  object that has a material the walker cannot evaluate exactly (a texture, a colour attribute,
  a ColorRamp, a Principled specular layer, a Light Path trick, an unknown shader), once, at the
  export's frame, onto temporary copies of the evaluated meshes; the corner values are averaged
  per face.  That is what Cycles' own EMIT + DIFFUSE bake sees.  Under a Principled BSDF's
  specular layer or coat that diffuse colour is what the bake shows; light leaves the surface
  with the colour beneath the layer, from a second DIFFUSE COLOR pass with the layer off (Cycles,
  reflective caustics off, shades a surface reached after a diffuse bounce without it).  A
  Principled BSDF inside a node group keeps its layer in that pass: there the shown colour
  carries the light too.

Animated materials combine both: Cycles' per-face value at the export's frame times the
walker's per-frame change (its value at frame t over its value at the export's frame, per
channel), so an animated strength or colour is followed per frame without a render per frame.

Nothing here leaves anything behind in the .blend: the temporary objects, meshes and colour
attributes are removed and the selection, active object and render settings restored, also
when Cycles fails.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

import bpy
import numpy as np

__all__ = ["Radiometry", "bake_faces", "evaluate", "is_animated", "MAX_REFLECTANCE"]

#: Reflectance given to faces without a material (Blender's default grey).
DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
#: Upper bound on reflectance: the solver needs ρ < 1 to converge.
MAX_REFLECTANCE = 0.999

_SHADERS_WITHOUT_DIFFUSE = {
    "ShaderNodeBsdfGlossy",
    "ShaderNodeBsdfAnisotropic",
    "ShaderNodeBsdfGlass",
    "ShaderNodeBsdfRefraction",
    "ShaderNodeBsdfTransparent",
    "ShaderNodeBsdfTranslucent",
    "ShaderNodeBsdfHair",
    "ShaderNodeBsdfHairPrincipled",
    "ShaderNodeBsdfToon",
    "ShaderNodeBsdfSheen",
    "ShaderNodeHoldout",
    "ShaderNodeSubsurfaceScattering",
    "ShaderNodeBsdfMetallic",
    "ShaderNodeBsdfRayPortal",
}


@dataclass
class Radiometry:
    """ρ and Lₑ of a material (RGB), and whether they are what Cycles would give.

    ``exact`` is False when some input is linked to a node the walker does not evaluate (the
    values then treat that node's output as 1, so that ratios over frames still follow what
    is animated) or when the shader's diffuse colour depends on Cycles' layering.
    ``reasons`` says why, for the bake report.
    """

    rho: np.ndarray
    emit: np.ndarray
    exact: bool = True
    reasons: list[str] = field(default_factory=list)
    #: Some input is linked to a node the walker does not evaluate (a texture, an attribute…):
    #: the values may vary over a face and need Cycles on the object itself.
    varies: bool = False
    #: A Principled BSDF's specular layer or coat is on: Cycles' diffuse colour under it (what
    #: the bake shows) is dimmer than the one that carries light (see :func:`bake_faces`).
    glossy_layers: bool = False


def _follow(socket: bpy.types.NodeSocket) -> bpy.types.NodeSocket | None:
    """The output socket feeding ``socket``, through reroutes; None if unlinked or muted."""
    seen = 0
    while socket.is_linked and seen < 64:
        link = socket.links[0]
        if getattr(link, "is_muted", False) or not getattr(link, "is_valid", True):
            return None
        node = link.from_node
        if node.bl_idname == "NodeReroute":
            socket = node.inputs[0]
            seen += 1
            continue
        return link.from_socket
    return None


def _colour(socket: bpy.types.NodeSocket, out: Radiometry, what: str) -> np.ndarray:
    """Constant RGB of an input: its value, an RGB node's or a Value node's; anything else
    linked counts as 1 (the caller's value is then not exact)."""
    src = _follow(socket)
    if src is None:
        v = socket.default_value
        try:
            return np.array(v[:3], dtype=np.float64)
        except TypeError:
            return np.full(3, float(v))
    node = src.node
    if node.bl_idname == "ShaderNodeRGB":
        return np.array(node.outputs[0].default_value[:3], dtype=np.float64)
    if node.bl_idname == "ShaderNodeValue":
        return np.full(3, float(node.outputs[0].default_value))
    out.exact = False
    out.varies = True
    out.reasons.append(f"{what} comes from a {node.bl_idname.removeprefix('ShaderNode')} node")
    return np.ones(3)


def _value(socket: bpy.types.NodeSocket, out: Radiometry, what: str) -> float:
    """Constant value of a float input (its value, or a Value node's); a linked one counts as
    its unlinked value and makes the result not exact."""
    src = _follow(socket)
    if src is None:
        return float(socket.default_value)
    if src.node.bl_idname == "ShaderNodeValue":
        return float(src.node.outputs[0].default_value)
    out.exact = False
    out.varies = True
    out.reasons.append(f"{what} comes from a {src.node.bl_idname.removeprefix('ShaderNode')} node")
    return float(socket.default_value)


def _input(node: bpy.types.Node, *names: str) -> bpy.types.NodeSocket | None:
    for name in names:
        s = node.inputs.get(name)
        if s is not None:
            return s
    return None


def _principled(node: bpy.types.Node, out: Radiometry) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse colour Base·(1−metallic)·(1−transmission)·alpha and emission Colour·Strength·alpha.

    Exact when the layers that take energy from the diffuse one in Cycles are off (specular
    IOR level, coat, sheen, subsurface weights 0)."""
    base = _colour(node.inputs["Base Color"], out, "Base Color")
    metallic = _value(node.inputs["Metallic"], out, "Metallic")
    trans_in = _input(node, "Transmission Weight", "Transmission")
    trans = _value(trans_in, out, "Transmission") if trans_in is not None else 0.0
    alpha = _value(node.inputs["Alpha"], out, "Alpha") if "Alpha" in node.inputs else 1.0
    layers = []
    for label, names in (
        ("a specular layer", ("Specular IOR Level", "Specular")),
        ("a coat", ("Coat Weight",)),
        ("sheen", ("Sheen Weight", "Sheen")),
        ("subsurface scattering", ("Subsurface Weight", "Subsurface")),
    ):
        s = _input(node, *names)
        if s is not None and (s.is_linked or float(s.default_value) != 0.0):
            layers.append(label)
    if layers and (metallic < 1.0 and trans < 1.0):
        out.glossy_layers = out.glossy_layers or any(
            label in layers for label in ("a specular layer", "a coat")
        )
        out.exact = False
        out.reasons.append("Principled BSDF with " + ", ".join(layers) + " (its diffuse share is Cycles')")
    rho = base * (1.0 - metallic) * (1.0 - trans) * alpha
    emit_in = _input(node, "Emission Color", "Emission")
    strength_in = _input(node, "Emission Strength")
    emit = np.zeros(3)
    if emit_in is not None:
        strength = _value(strength_in, out, "Emission Strength") if strength_in is not None else 1.0
        if strength != 0.0:
            emit = _colour(emit_in, out, "Emission Color") * strength * alpha
    return rho, emit


def _closure(
    socket: bpy.types.NodeSocket, out: Radiometry, depth: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(ρ, Lₑ) of the closure that reaches input ``socket`` (a shader socket)."""
    zero = np.zeros(3)
    src = _follow(socket)
    if src is None or depth > 64:
        return zero, zero
    node = src.node
    kind = node.bl_idname
    if getattr(node, "mute", False):
        # A muted shader node passes its first shader input through.
        for s in node.inputs:
            if s.type == "SHADER":
                return _closure(s, out, depth + 1)
        return zero, zero
    if kind == "ShaderNodeBsdfPrincipled":
        return _principled(node, out)
    if kind == "ShaderNodeBsdfDiffuse":
        return _colour(node.inputs["Color"], out, "Diffuse Color"), zero
    if kind == "ShaderNodeEmission":
        strength = _value(node.inputs["Strength"], out, "Emission Strength")
        return zero, _colour(node.inputs["Color"], out, "Emission Color") * strength
    if kind == "ShaderNodeAddShader":
        r1, e1 = _closure(node.inputs[0], out, depth + 1)
        r2, e2 = _closure(node.inputs[1], out, depth + 1)
        return r1 + r2, e1 + e2
    if kind == "ShaderNodeMixShader":
        fac = min(max(_value(node.inputs[0], out, "Mix Shader factor"), 0.0), 1.0)
        r1, e1 = _closure(node.inputs[1], out, depth + 1)
        r2, e2 = _closure(node.inputs[2], out, depth + 1)
        return (1.0 - fac) * r1 + fac * r2, (1.0 - fac) * e1 + fac * e2
    if kind in _SHADERS_WITHOUT_DIFFUSE:
        # No diffuse reflection and no emission: what Cycles' DIFFUSE and EMIT passes give.
        return zero, zero
    out.exact = False
    out.reasons.append(f"shader {kind.removeprefix('ShaderNode')} is evaluated by Cycles")
    return zero, zero


def evaluate(mat: bpy.types.Material | None) -> Radiometry:
    """ρ (clamped to [0, 0.999]) and Lₑ of ``mat`` at the current frame, by the node walker.

    A material without nodes renders in Cycles as a diffuse surface of its viewport colour;
    no material is Blender's default grey.
    """
    if mat is None:
        return Radiometry(np.array(DEFAULT_REFLECTANCE), np.zeros(3))
    out = Radiometry(np.array(mat.diffuse_color[:3], dtype=np.float64), np.zeros(3))
    nt = mat.node_tree
    with warnings.catch_warnings():
        # 5.0 deprecates ``use_nodes`` (reading it warns); before, False means "no nodes".
        warnings.simplefilter("ignore", DeprecationWarning)
        uses_nodes = bool(getattr(mat, "use_nodes", True))
    if nt is not None and uses_nodes:
        node = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
        surface = node.inputs.get("Surface") if node is not None else None
        if surface is not None:
            out.rho, out.emit = _closure(surface, out)
    out.rho = np.clip(out.rho, 0.0, MAX_REFLECTANCE)
    out.emit = np.maximum(out.emit, 0.0)
    return out


def _animated(idb: bpy.types.ID | None, seen: set[int]) -> bool:
    if idb is None or id(idb) in seen:
        return False
    seen.add(id(idb))
    ad = getattr(idb, "animation_data", None)
    if ad is not None and (ad.action is not None or len(ad.drivers) > 0 or len(ad.nla_tracks) > 0):
        return True
    nt = getattr(idb, "node_tree", None)
    if nt is not None and nt is not idb and _animated(nt, seen):
        return True
    for node in getattr(idb, "nodes", ()):
        tree = getattr(node, "node_tree", None)  # node groups
        if tree is not None and _animated(tree, seen):
            return True
    return False


def is_animated(mat: bpy.types.Material | None) -> bool:
    """Whether keyframes, drivers or NLA strips can change ``mat`` (its node tree, its node
    groups) over the frames; a material that is not is read once."""
    return _animated(mat, set())


# ------------------------------------------------------------------------------------------------
# Cycles' DIFFUSE COLOR and EMIT passes, per face
# ------------------------------------------------------------------------------------------------


@dataclass
class BakeItem:
    """One object to evaluate: its evaluated object, its materials (as the user set them) and
    the material index of each polygon of the evaluated mesh."""

    name: str
    ob_eval: bpy.types.Object | None
    materials: Sequence[bpy.types.Material | None]
    material_index: np.ndarray


def _proxy_quad() -> bpy.types.Mesh:
    """A unit quad, for a material whose value is the same everywhere."""
    me = bpy.data.meshes.new("sthr_material_pass")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [], [(0, 1, 2, 3)])
    return me


_TEMP_ATTR = "sthr_material_pass"


def _corner_colours(me: bpy.types.Mesh) -> np.ndarray:
    attr = me.color_attributes[_TEMP_ATTR]
    buf = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3].astype(np.float64)


def _face_means(me: bpy.types.Mesh, corners: np.ndarray) -> np.ndarray:
    n = len(me.polygons)
    start = np.empty(n, np.int32)
    total = np.empty(n, np.int32)
    me.polygons.foreach_get("loop_start", start)
    me.polygons.foreach_get("loop_total", total)
    sums = np.add.reduceat(corners, start, axis=0) if n else np.zeros((0, 3))
    return sums / np.maximum(total, 1)[:, None]


#: Inputs of a Principled BSDF that switch on its glossy layers: Cycles leaves those layers out
#: of a surface reached after a diffuse bounce when reflective caustics are off.
_GLOSSY_LAYER_INPUTS = ("Specular IOR Level", "Specular", "Coat Weight")


def _without_glossy_layers(mat: bpy.types.Material | None) -> bpy.types.Material | None:
    """A temporary copy of ``mat`` with the specular layer and coat of every Principled BSDF of
    its node tree off, and without its animation (so it keeps its values at the current frame)."""
    if mat is None:
        return None
    cp = mat.copy()
    for idb in (cp, cp.node_tree):
        if idb is not None and idb.animation_data is not None:
            idb.animation_data_clear()
    nt = cp.node_tree
    if nt is not None:
        for node in nt.nodes:
            if node.bl_idname != "ShaderNodeBsdfPrincipled":
                continue
            for name in _GLOSSY_LAYER_INPUTS:
                sock = node.inputs.get(name)
                if sock is None:
                    continue
                for link in list(sock.links):
                    nt.links.remove(link)
                sock.default_value = 0.0
    return cp


def bake_faces(
    context: bpy.types.Context,
    depsgraph: bpy.types.Depsgraph,
    items: Sequence[BakeItem],
    carried: Collection[str] = (),
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """Per-polygon diffuse colour and emitted radiance of ``items`` as Cycles shades them, and
    for the items named in ``carried`` the diffuse colour that carries light.

    An item without an evaluated object is one material on a unit quad (for a material that is
    the same everywhere; one polygon).  Bakes Cycles' DIFFUSE (colour only) and EMIT passes to
    a corner colour attribute of a temporary copy of each evaluated mesh (same polygons, same
    material indices, the user's materials, placed where the object is so object-space
    textures agree), one sample, and averages the corners of each polygon.  Raises
    ``RuntimeError`` (with Cycles' message) if the bake fails; the .blend is left as it was
    either way.

    The colour that carries light is a second DIFFUSE COLOR pass with temporary copies of the
    materials whose Principled BSDFs have their specular layer and coat off.  Cycles shades a
    surface the bake looks at with the diffuse colour under its specular layer, which that
    layer dims by its albedo along the normal (0.963 × Base Color for Blender's default
    Principled BSDF), and a surface reached after a diffuse bounce, with reflective caustics
    off, without that layer: with Base Color.
    """
    scene = context.scene
    view_layer = context.view_layer
    temps: list[tuple[BakeItem, bpy.types.Object, bpy.types.Mesh]] = []
    copies: dict[int, bpy.types.Material | None] = {}
    saved_selection = [ob for ob in view_layer.objects if ob.select_get(view_layer=view_layer)]
    saved_active = view_layer.objects.active
    saved = {
        "engine": scene.render.engine,
        "samples": scene.cycles.samples,
        "target": scene.render.bake.target,
        "use_selected_to_active": scene.render.bake.use_selected_to_active,
    }
    out: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]] = {}
    try:
        for item in items:
            if item.ob_eval is None:
                me = _proxy_quad()
            else:
                me = bpy.data.meshes.new_from_object(item.ob_eval, preserve_all_data_layers=True, depsgraph=depsgraph)
            me.materials.clear()
            for m in item.materials:
                me.materials.append(m)
            if len(me.polygons) == len(item.material_index):
                me.polygons.foreach_set("material_index", np.ascontiguousarray(item.material_index, np.int32))
            attr = me.color_attributes.new(_TEMP_ATTR, "FLOAT_COLOR", "CORNER")
            me.color_attributes.active_color = attr
            ob = bpy.data.objects.new("sthr_material_pass", me)
            if item.ob_eval is not None:
                ob.matrix_world = item.ob_eval.matrix_world.copy()
            scene.collection.objects.link(ob)
            temps.append((item, ob, me))
        for ob in saved_selection:
            ob.select_set(False, view_layer=view_layer)
        for _, ob, _ in temps:
            ob.select_set(True, view_layer=view_layer)
        view_layer.objects.active = temps[0][1]
        scene.render.engine = "CYCLES"
        scene.cycles.samples = 1
        scene.render.bake.use_selected_to_active = False

        def bake(kind: str, passes: set[str]) -> dict[str, np.ndarray]:
            kwargs = {"type": kind, "target": "VERTEX_COLORS", "use_selected_to_active": False}
            if passes:
                kwargs["pass_filter"] = passes
            with context.temp_override(
                scene=scene, view_layer=view_layer, active_object=temps[0][1], selected_objects=[t[1] for t in temps]
            ):
                bpy.ops.object.bake(**kwargs)
            return {item.name: _face_means(me, _corner_colours(me)) for item, _, me in temps}

        shown = bake("DIFFUSE", {"COLOR"})
        emitted = bake("EMIT", set())
        light: dict[str, np.ndarray] = {}
        if any(item.name in carried for item, _, _ in temps):
            for item, _, me in temps:
                if item.name not in carried:
                    continue
                for i, m in enumerate(item.materials):
                    key = 0 if m is None else m.as_pointer()
                    if key not in copies:
                        copies[key] = _without_glossy_layers(m)
                    me.materials[i] = copies[key]
            light = bake("DIFFUSE", {"COLOR"})
        for item, _, _ in temps:
            rho = np.clip(shown[item.name], 0.0, MAX_REFLECTANCE)
            rho_t = np.clip(light[item.name], 0.0, MAX_REFLECTANCE) if item.name in carried else None
            out[item.name] = (rho, np.maximum(emitted[item.name], 0.0), rho_t)
    finally:
        for _, ob, me in temps:
            bpy.data.objects.remove(ob)
            bpy.data.meshes.remove(me)
        for cp in copies.values():
            if cp is not None:
                bpy.data.materials.remove(cp)
        for ob in saved_selection:
            try:
                ob.select_set(True, view_layer=view_layer)
            except ReferenceError:
                pass
        view_layer.objects.active = saved_active
        scene.render.engine = saved["engine"]
        scene.cycles.samples = saved["samples"]
        scene.render.bake.target = saved["target"]
        scene.render.bake.use_selected_to_active = saved["use_selected_to_active"]
    return out


# ------------------------------------------------------------------------------------------------
# Per face and per frame
# ------------------------------------------------------------------------------------------------


@dataclass
class ObjectMaterials:
    """The material side of one exported mesh: its slots (as the user set them), the material
    index of each polygon of its evaluated mesh, and the polygon of each solver face."""

    name: str
    ob_eval: bpy.types.Object
    slots: list[bpy.types.Material | None]
    material_index: np.ndarray
    face_polygons: np.ndarray

    def face_slots(self) -> np.ndarray:
        n = max(len(self.slots), 1)
        return np.clip(self.material_index[self.face_polygons], 0, n - 1)


@dataclass
class FaceRadiometry:
    """What the solver gets for one object: ρ and Lₑ per face, Lₑ's factor per frame, and the
    reflectance the bake shows where it is not ρ."""

    reflectance: np.ndarray
    emission: np.ndarray
    emission_scale: np.ndarray | None
    #: The reflectance the bake shows, where it differs from ``reflectance`` (which carries
    #: light): the diffuse colour under a specular layer or coat. ``None`` where they agree.
    shown: np.ndarray | None = None


def _key(mat: bpy.types.Material | None) -> int:
    return 0 if mat is None else mat.as_pointer()


def _label(mat: bpy.types.Material | None) -> str:
    return "no material" if mat is None else f"material '{mat.name}'"


def _frames(frame_start: int, ks: np.ndarray) -> str:
    a, b = frame_start + int(ks.min()), frame_start + int(ks.max())
    return f"frame {a}" if a == b else f"frames {a}–{b}"


class MaterialTracker:
    """Evaluates the materials of the exported meshes at the export's frame (walker, and Cycles
    where the walker is not exact), then the animated ones at every frame (:meth:`sample`, called
    from the export's frame loop), and combines them per face (:meth:`finish`).

    Per frame t, an animated slot's emission on a face is Cycles'(or the walker's) value at the
    export's frame times walker(t)/walker(export frame), per channel.  The solver takes an
    object's emission as Lₑ(face) · s(t): when the slots of an object change by different
    factors, or a colour changes hue, s(t) follows the object's total emitted luminance and a
    warning says so.  Reflectance is constant in the solver: an animated diffuse colour is
    baked at the export's frame, with a warning naming the material and its frames.
    """

    def __init__(
        self,
        context: bpy.types.Context,
        depsgraph: bpy.types.Depsgraph,
        objects: list[ObjectMaterials],
        frame_start: int,
        frame_count: int,
        warnings: list[str],
    ) -> None:
        self.objects = objects
        self.frame_start = frame_start
        self.frame_count = frame_count
        self.ref_frame = int(context.scene.frame_current)
        self.warnings = warnings
        self.unique: dict[int, bpy.types.Material | None] = {}
        for o in objects:
            for m in o.slots or [None]:
                self.unique.setdefault(_key(m), m)
        self.ref = {k: evaluate(m) for k, m in self.unique.items()}
        # ρ shown, Lₑ and ρ carried at the export's frame: the walker's, or Cycles' for a
        # material only it knows (the two ρ differ under a glossy layer).
        self.value = {k: (r.rho, r.emit, r.rho) for k, r in self.ref.items()}
        self.animated = [k for k, m in self.unique.items() if is_animated(m)]
        self.samples = np.zeros((frame_count, len(self.animated), 2, 3))
        # Per object baked by Cycles: ρ shown, Lₑ and ρ carried per polygon.
        self.baked: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        textured = sorted({_label(self.unique[k]) + ": " + r.reasons[0] for k, r in self.ref.items() if r.varies})
        # Cycles on the object itself where a material may vary over a face; on one quad per
        # material where it is constant but only Cycles knows its value (a specular layer).
        need = [o for o in objects if any(self.ref[_key(m)].varies for m in (o.slots or [None]))]
        proxies = [k for k, r in self.ref.items() if not r.exact and not r.varies]
        items = [BakeItem(o.name, o.ob_eval, o.slots, o.material_index) for o in need]
        items += [BakeItem(f"\0material:{k}", None, [self.unique[k]], np.zeros(1, np.int32)) for k in proxies]
        if items:
            # The colour that carries light, where a glossy layer dims the one shown.
            layered = {k for k, r in self.ref.items() if r.glossy_layers}
            proxy_key = {f"\0material:{k}": k for k in proxies}
            carried = {
                it.name
                for it in items
                if proxy_key.get(it.name) in layered or any(_key(m) in layered for m in it.materials)
            }
            try:
                baked = bake_faces(context, depsgraph, items, carried)
            except (RuntimeError, TypeError) as exc:
                names = ", ".join(f"'{o.name}'" for o in need) or ", ".join(_label(self.unique[k]) for k in proxies)
                warnings.append(
                    f"Cycles could not evaluate the materials of {names} ({exc}); their constant node values are used"
                )
                baked = {}
            for name, (rho, emit, rho_t) in baked.items():
                rho_t = rho if rho_t is None else rho_t
                k = proxy_key.get(name)
                if k is not None:
                    self.value[k] = (rho[0], emit[0], rho_t[0])
                else:
                    self.baked[name] = (rho, emit, rho_t)
        for line in textured:
            warnings.append(f"{line}: evaluated by Cycles at frame {self.ref_frame}, averaged over each face")

    def sample(self, k: int) -> None:
        """Evaluate the animated materials at the frame the scene is set to (index ``k``)."""
        for i, key in enumerate(self.animated):
            r = evaluate(self.unique[key])
            self.samples[k, i, 0] = r.rho
            self.samples[k, i, 1] = r.emit

    def finish(self) -> dict[str, FaceRadiometry]:
        """ρ and Lₑ per solver face of every object, and its emission factor per frame."""
        n = self.frame_count
        index = {key: i for i, key in enumerate(self.animated)}
        self._warn_reflectance(index)
        out: dict[str, FaceRadiometry] = {}
        for o in self.objects:
            slots = o.slots or [None]
            face_slot = o.face_slots()
            keys = [_key(m) for m in slots]
            if o.name in self.baked:
                rho, emit_ref, rho_t = (a[o.face_polygons] for a in self.baked[o.name])
            else:
                rho, emit_ref, rho_t = (np.array([self.value[k][i] for k in keys])[face_slot] for i in range(3))
            # Per slot and frame: the factor on the reference emission, per channel.
            factors = np.ones((n, len(slots), 3))
            moving = False
            for s, key in enumerate(keys):
                if key not in index:
                    continue
                walk = self.samples[:, index[key], 1]  # (N, 3)
                w_ref = self.ref[key].emit
                if not np.any(walk != w_ref[None, :]):
                    continue
                moving = True
                on = face_slot == s
                ok = w_ref > 0.0
                factors[:, s, ok] = walk[:, ok] / w_ref[ok]
                if not ok.all() and (walk[:, ~ok] > 0.0).any():
                    # Dark at the export's frame: the walker's own values, where Cycles' are 0.
                    emit_ref[on] = np.where(ok[None, :], emit_ref[on], 1.0)
                    factors[:, s, ~ok] = walk[:, ~ok]
                    if not self.ref[key].exact:
                        self.warnings.append(
                            f"{_label(self.unique[key])} emits nothing at frame {self.ref_frame}: its animated "
                            "emission is taken from its node values, without its textures"
                        )
            scale = None
            emission = emit_ref
            if moving:
                emission, scale = self._factor(o, emit_ref, face_slot, factors)
            rho = np.clip(rho, 0.0, MAX_REFLECTANCE)
            # Light is carried with rho_t; where it has none of a channel the bake shows, the
            # shown colour carries it too (the solver needs ρ > 0 wherever ρ_shown is).
            rho_t = np.where((rho_t > 0.0) | (rho == 0.0), np.clip(rho_t, 0.0, MAX_REFLECTANCE), rho)
            shown = None if np.array_equal(rho_t, rho) else rho
            out[o.name] = FaceRadiometry(rho_t, np.maximum(emission, 0.0), scale, shown)
        return out

    def _factor(
        self, o: ObjectMaterials, emit_ref: np.ndarray, face_slot: np.ndarray, factors: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lₑ(face, t) = emit_ref(face) · factors(t, slot, channel) written as Lₑ(face) · s(t)."""
        n, ns, _ = factors.shape
        # Total emitted RGB per slot at the reference (sum over its faces; areas cancel out in
        # the check, which is per slot).
        per_slot = np.zeros((ns, 3))
        np.add.at(per_slot, face_slot, emit_ref)
        total = np.einsum("sc,nsc->nc", per_slot, factors)  # (N, 3)
        lum = total.sum(axis=1)
        r = int(np.argmax(lum))
        if lum[r] <= 0.0:
            return emit_ref * 0.0, np.zeros(n)
        scale = lum / lum[r]
        emission = emit_ref * factors[r][face_slot]
        emitting = (per_slot > 0.0).any(axis=1)
        want = factors[:, emitting, :] * per_slot[None, emitting, :]
        got = scale[:, None, None] * factors[r][None, emitting, :] * per_slot[None, emitting, :]
        if np.abs(want - got).max() > 1e-6 * max(float(np.abs(want).max()), 1e-300):
            self.warnings.append(
                f"object '{o.name}': its emission changes in colour, or by different factors in different "
                "materials, over the frames; the solver takes one brightness curve per object, so its "
                "emission follows the object's total brightness (colour at the brightest frame)"
            )
        return emission, scale

    def _warn_reflectance(self, index: dict[int, int]) -> None:
        for key, i in index.items():
            rho = self.samples[:, i, 0]
            diff = np.abs(rho - self.ref[key].rho[None, :]).max(axis=1)
            ks = np.flatnonzero(diff > 1e-6)
            if len(ks):
                self.warnings.append(
                    f"{_label(self.unique[key])}: its diffuse colour changes over {_frames(self.frame_start, ks)}; "
                    f"reflectance is constant in the solver, so the bake uses its value at frame {self.ref_frame}"
                )


def walker_faces(o: ObjectMaterials) -> tuple[np.ndarray, np.ndarray]:
    """ρ and Lₑ per solver face by the node walker alone, at the current frame (for
    instances, which only occlude and reflect: no Cycles pass, no per-frame tracking)."""
    slots = o.slots or [None]
    table = [evaluate(m) for m in slots]
    face_slot = o.face_slots()
    rho = np.array([r.rho for r in table])[face_slot]
    emit = np.array([r.emit for r in table])[face_slot]
    return rho, emit
