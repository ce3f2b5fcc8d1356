"""Cycles parity (issue 15, item 7): small scenes, one per feature, baked by Cycles and by the add-on.

Each *row* builds a small scene (a few hundred vertices at most) in the current, empty scene and
names the mesh objects to compare and the frames to compare them at.  :func:`compare` bakes the
scene with Cycles (EMIT + DIFFUSE with DIRECT, INDIRECT and COLOR to a POINT colour attribute,
adaptive sampling off, 32 diffuse bounces, no glossy or transmission bounces) twice with two
seeds, and with the add-on (``bpy.ops.sthr.bake()``, its ``sthr_radiance`` corner attribute
averaged per vertex), and returns per object and frame:

* both per-object means (over vertices and RGB; Cycles' is the mean of its two bakes),
* their ratio (add-on / Cycles) and the per-vertex relative L1 ``Σ|a − c| / Σ|c|``,
* Cycles' own per-vertex L1 in that reference, ``Σ|c₁ − c₂| / (2 Σ|c|)`` (what the L1 would be
  if the add-on were exact),
* Cycles' noise σ of one bake's mean, two ways: ``|m₁ − m₂| / √2`` from the two seeds, and from
  the per-vertex differences ``√(Σ_v d_v² / 2) / V`` (vertices bake independently; one pair of
  means is a single draw, the per-vertex figure is the steadier estimate of the same σ).

Cycles' colour attributes are removed again and every scene and render setting it touched is
put back; what stays is the add-on's own result.  Used by ``test_blender_parity.py`` (low
samples) and ``examples/blender/parity.py`` (the long version).  Needs bpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import bpy
import numpy as np
from blender_helpers import add_shader_panel, box_arrays, mesh_object, node_material

from space_time_radiosity.blender import compat
from space_time_radiosity.core.settings import QUALITY_PRESETS

ATTR = "sthr_parity_cycles"
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Built:
    """What a row's builder made: the mesh objects to compare and the frames to compare at."""

    objects: tuple[str, ...]
    frames: tuple[int, ...] = (1,)


@dataclass(frozen=True)
class Row:
    name: str
    feature: str
    build: Callable[[], Built]


@dataclass(frozen=True)
class Result:
    row: str
    frame: int
    object: str
    cycles_mean: float
    addon_mean: float
    ratio: float
    l1: float
    sigma_pair: float  # |m1 - m2| / sqrt(2): σ of one Cycles bake's mean from the two seeds
    sigma_vertex: float  # the same σ from the per-vertex differences
    l1_noise: float  # Cycles' own per-vertex L1 in the reference: Σ|c₁ − c₂| / (2 Σ|c|)
    spp: int
    threshold: float

    @property
    def sigma(self) -> float:
        return max(self.sigma_pair, self.sigma_vertex)

    @property
    def tolerance(self) -> float:
        """|ratio − 1| allowed: 4σ/mean of Cycles' noise plus the threshold ε of the preset."""
        return 4.0 * self.sigma / max(self.cycles_mean, 1e-12) + self.threshold

    @property
    def within_tolerance(self) -> bool:
        return abs(self.ratio - 1.0) <= self.tolerance


# --------------------------------------------------------------------------------- materials


def diffuse(name: str, rho: Sequence[float]) -> bpy.types.Material:
    mat, nt, out = node_material(name)
    d = nt.nodes.new("ShaderNodeBsdfDiffuse")
    d.inputs["Color"].default_value = (*rho, 1.0)
    nt.links.new(d.outputs[0], out.inputs["Surface"])
    return mat


def principled(name: str, base: Vec3) -> bpy.types.Material:
    """A Principled BSDF with its default specular layer (Specular IOR Level as created), roughness 0.5."""
    mat, nt, out = node_material(name)
    p = nt.nodes.new("ShaderNodeBsdfPrincipled")
    p.inputs["Base Color"].default_value = (*base, 1.0)
    p.inputs["Roughness"].default_value = 0.5
    nt.links.new(p.outputs["BSDF"], out.inputs["Surface"])
    return mat


def image_material(name: str, texels: np.ndarray) -> bpy.types.Material:
    """A Diffuse BSDF whose colour is a small float image (texels (h, w, 3), linear), UV-mapped."""
    h, w, _ = texels.shape
    img = bpy.data.images.new(name, w, h, float_buffer=True)
    px = np.ones((h, w, 4), np.float32)
    px[..., :3] = texels
    img.pixels.foreach_set(px.ravel())
    img.pack()
    mat, nt, out = node_material(name)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = "Linear"
    d = nt.nodes.new("ShaderNodeBsdfDiffuse")
    nt.links.new(tex.outputs["Color"], d.inputs["Color"])
    nt.links.new(d.outputs[0], out.inputs["Surface"])
    return mat


# --------------------------------------------------------------------------------- geometry


def grid(name: str, origin: Vec3, u: Vec3, v: Vec3, nu: int, nv: int, material: bpy.types.Material) -> bpy.types.Object:
    """A flat nu × nv quad grid spanning origin + s·u + t·v (s, t in [0, 1]), normal u × v, with UVs (s, t)."""
    o, uu, vv = (np.asarray(x, np.float64) for x in (origin, u, v))
    verts = [tuple(o + (i / nu) * uu + (j / nv) * vv) for j in range(nv + 1) for i in range(nu + 1)]
    faces = []
    for j in range(nv):
        for i in range(nu):
            a = j * (nu + 1) + i
            faces.append((a, a + 1, a + nu + 2, a + nu + 1))
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    uv = me.uv_layers.new(name="UVMap")
    loops = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", loops)
    st = np.array([(k % (nu + 1) / nu, k // (nu + 1) / nv) for k in range(len(verts))], np.float32)
    uv.data.foreach_set("uv", st[loops].ravel())
    me.materials.append(material)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def room(name: str, size: Vec3, divisions: int, material: bpy.types.Material) -> bpy.types.Object:
    """A closed box room centred on the origin, its faces pointing in, each side d × d quads."""
    v, s, i = box_arrays(1.0, divisions, inward=True)
    ob = mesh_object(name, v * np.asarray(size, np.float32), s, i)
    ob.data.materials.append(material)
    return ob


def _light(name: str, kind: str, location: Vec3, rotation: Vec3 = (0.0, 0.0, 0.0), **props: float) -> bpy.types.Object:
    data = bpy.data.lights.new(name, kind)
    for k, val in props.items():
        setattr(data, k, val)
    ob = bpy.data.objects.new(name, data)
    ob.location = location
    ob.rotation_euler = rotation
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _frames(start: int, end: int) -> None:
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = start, end
    scene.frame_set(start)


# --------------------------------------------------------------------------------- rows

ROOM = (3.0, 3.0, 2.5)


def _panel_room(strength: float) -> tuple[Built, bpy.types.Node]:
    walls = room("Room", ROOM, 4, diffuse("Walls", (0.6, 0.6, 0.6)))
    mat, emission = add_shader_panel("PanelGlow", 0.5, (1.0, 0.8, 0.6), strength)
    # A 0.8 m square panel 0.2 m under the ceiling, facing down (it emits from both sides).
    grid("Panel", (-0.4, 0.4, 1.05), (0.8, 0.0, 0.0), (0.0, -0.8, 0.0), 2, 2, mat)
    return Built((walls.name, "Panel")), emission


def build_add_shader_room() -> Built:
    """(a) A closed room lit only by a Diffuse + Emission (Add Shader) panel."""
    _frames(1, 1)
    return _panel_room(8.0)[0]


def _area_room(material: Callable[[str, Vec3], bpy.types.Material]) -> Built:
    _frames(1, 1)
    walls = room("Room", ROOM, 4, material("Plaster", (0.6, 0.6, 0.6)))
    grid("Rug", (-0.75, -0.75, -1.24), (1.5, 0.0, 0.0), (0.0, 1.5, 0.0), 3, 3, material("Floor", (0.4, 0.5, 0.6)))
    _light("Area", "AREA", (0.0, 0.0, 0.9), energy=150.0, size=1.0)
    return Built((walls.name, "Rug"))


def build_area_room() -> Built:
    """A closed room of Diffuse BSDF walls with a rug, lit by a 1 m area light (row (b) without its specular layer)."""
    return _area_room(diffuse)


def build_principled_room() -> Built:
    """(b) The area-lit room in Principled BSDF (default specular layer, roughness 0.5)."""
    return _area_room(principled)


def build_image_wall() -> Built:
    """(c) A wall with a 4 × 4 texel image (UV-mapped, linear filtering) lit by an area light, and a floor."""
    _frames(1, 1)
    rng = np.random.default_rng(7)
    texels = rng.uniform(0.1, 0.9, (4, 4, 3)).astype(np.float32)
    wall = grid("Wall", (-1.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 0.0, 2.0), 8, 8, image_material("Tiles", texels))
    floor = grid("Floor", (-1.0, -2.0, 0.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), 8, 8, diffuse("Grey", (0.5, 0.5, 0.5)))
    _light("Area", "AREA", (0.0, -1.5, 1.2), (math.pi / 2 - 0.3, 0.0, 0.0), energy=80.0, size=0.5)
    return Built((wall.name, floor.name))


def build_world_plane() -> Built:
    """(d) A one-sided plane (Surfaces: One-sided) under a uniform World colour × strength: ρ·L."""
    _frames(1, 1)
    scene = bpy.context.scene
    scene.sthr.surfaces = "ONE_SIDED"
    w = bpy.data.worlds.new("Sky")
    bg = compat.node_tree(w).nodes["Background"]
    bg.inputs["Color"].default_value = (0.8, 0.6, 0.4, 1.0)
    bg.inputs["Strength"].default_value = 2.0
    scene.world = w
    plane = grid("Plane", (-1.0, -1.0, 0.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), 4, 4, diffuse("Half", (0.5, 0.5, 0.5)))
    return Built((plane.name,))


def _floor_under_sun() -> bpy.types.Object:
    floor = grid("Floor", (-2.0, -2.0, 0.0), (4.0, 0.0, 0.0), (0.0, 4.0, 0.0), 16, 16, diffuse("Grey", (0.5, 0.5, 0.5)))
    _light("Sun", "SUN", (0.0, 0.0, 5.0), (0.35, 0.2, 0.0), energy=3.0)
    return floor


def build_curve_and_text() -> Built:
    """(e) A bevelled curve and an extruded text object shadowing a floor under a sun."""
    _frames(1, 1)
    floor = _floor_under_sun()
    grey = diffuse("Prop", (0.6, 0.6, 0.6))
    cu = bpy.data.curves.new("Arc", "CURVE")
    cu.dimensions = "3D"
    cu.bevel_depth = 0.12
    cu.bevel_resolution = 2
    cu.resolution_u = 6
    sp = cu.splines.new("POLY")
    pts = [(-1.2, -0.8, 0.7), (-0.2, -1.0, 0.7), (0.8, -0.6, 0.7)]
    sp.points.add(len(pts) - 1)
    for p, co in zip(sp.points, pts):
        p.co = (*co, 1.0)
    cu.materials.append(grey)
    arc = bpy.data.objects.new("Arc", cu)
    bpy.context.scene.collection.objects.link(arc)
    txt = bpy.data.curves.new("Label", "FONT")
    txt.body = "T"
    txt.size = 1.2
    txt.extrude = 0.05
    txt.materials.append(grey)
    label = bpy.data.objects.new("Label", txt)
    label.location = (-0.3, 0.2, 0.9)
    bpy.context.scene.collection.objects.link(label)
    return Built((floor.name,))


def build_collection_instance() -> Built:
    """(f) A collection instance (an empty instancing a box from an unlinked collection) shadowing a floor."""
    _frames(1, 1)
    floor = _floor_under_sun()
    props = bpy.data.collections.new("Props")  # not linked to the scene: only its instance renders
    v, s, i = box_arrays(0.8, 1, inward=False)
    box = mesh_object("Crate", v, s, i)
    bpy.context.scene.collection.objects.unlink(box)
    props.objects.link(box)
    box.data.materials.append(diffuse("Wood", (0.6, 0.45, 0.3)))
    empty = bpy.data.objects.new("CrateInstance", None)
    empty.instance_type = "COLLECTION"
    empty.instance_collection = props
    empty.location = (0.2, -0.1, 0.9)
    bpy.context.scene.collection.objects.link(empty)
    return Built((floor.name,))


def build_keyframed_emission() -> Built:
    """(g) Room (a) with its panel's emission strength keyed linearly 2 → 10 over frames 1–9; frames 1 and 9."""
    _frames(1, 9)
    built, emission = _panel_room(2.0)
    sock = emission.inputs["Strength"]
    for f, val in ((1, 2.0), (9, 10.0)):
        sock.default_value = val
        sock.keyframe_insert("default_value", frame=f)
    for fc in compat.action_fcurves(emission.id_data.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    bpy.context.scene.frame_set(1)
    return Built(built.objects, frames=(1, 9))


ROWS: dict[str, Row] = {
    r.name: r
    for r in (
        Row("add_shader", "Diffuse + Emission (Add Shader) panel in a closed room", build_add_shader_room),
        Row("area_room", "closed room of Diffuse BSDF walls, area light", build_area_room),
        Row("principled", "Principled BSDF, default specular (roughness 0.5), area light", build_principled_room),
        Row("image", "image-textured wall (4 × 4 texels, UV-mapped)", build_image_wall),
        Row("world", "uniform World colour × strength, one-sided plane", build_world_plane),
        Row("curve_text", "bevelled curve and text shadowing a floor, sun", build_curve_and_text),
        Row("instance", "collection instance shadowing a floor, sun", build_collection_instance),
        Row("keyframed", "keyframed emission strength, frames 1 and 9", build_keyframed_emission),
    )
}


# --------------------------------------------------------------------------------- bakes


def _per_vertex(me: bpy.types.Mesh, corner_rgb: np.ndarray) -> np.ndarray:
    lv = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", lv)
    acc = np.zeros((len(me.vertices), 3))
    cnt = np.zeros(len(me.vertices))
    np.add.at(acc, lv, corner_rgb)
    np.add.at(cnt, lv, 1)
    return acc / np.maximum(cnt, 1)[:, None]


_CYCLES_KEYS = (
    "samples",
    "use_adaptive_sampling",
    "max_bounces",
    "diffuse_bounces",
    "glossy_bounces",
    "transmission_bounces",
    "caustics_reflective",
    "caustics_refractive",
    "seed",
    "use_animated_seed",
)


def cycles_bake(objects: Sequence[bpy.types.Object], frame: int, spp: int, seeds: Sequence[int]) -> list[dict[str, np.ndarray]]:
    """Cycles' EMIT + DIFFUSE (direct, indirect, colour) per vertex (V, 3) of each object, once per seed.

    The emission pass has no noise and is baked once; the diffuse pass once per seed.  Every
    setting touched (engine, Cycles settings, selection, active object and colour attribute,
    frame) is restored and the colour attributes made for the bake are removed.
    """
    scene = bpy.context.scene
    view_layer = bpy.context.view_layer
    c = scene.cycles
    saved_cycles = {k: getattr(c, k) for k in _CYCLES_KEYS}
    saved_engine = scene.render.engine
    saved_frame = (scene.frame_current, scene.frame_subframe)
    saved_select = {o.name: o.select_get() for o in view_layer.objects}
    saved_active = view_layer.objects.active
    saved_colour = {o.name: o.data.color_attributes.active_color_name for o in objects}
    try:
        scene.render.engine = "CYCLES"
        c.samples = spp
        c.use_adaptive_sampling = False
        c.max_bounces = 32
        c.diffuse_bounces = 32
        c.glossy_bounces = 0
        c.transmission_bounces = 0
        c.caustics_reflective = False
        c.caustics_refractive = False
        c.use_animated_seed = False
        scene.frame_set(frame)
        for o in view_layer.objects:
            o.select_set(o in objects)
        for o in objects:
            o.data.color_attributes.new(ATTR, "FLOAT_COLOR", "POINT")
            o.data.color_attributes.active_color_name = ATTR
        view_layer.objects.active = objects[0]

        def bake(kind: str, pass_filter: set[str]) -> dict[str, np.ndarray]:
            bpy.ops.object.bake(type=kind, pass_filter=pass_filter, target="VERTEX_COLORS", margin=0)
            out = {}
            for o in objects:
                b = np.empty(len(o.data.vertices) * 4, np.float32)
                o.data.attributes[ATTR].data.foreach_get("color", b)
                out[o.name] = b.reshape(-1, 4)[:, :3].astype(np.float64)
            return out

        emit = bake("EMIT", set())
        results = []
        for seed in seeds:
            c.seed = seed
            dif = bake("DIFFUSE", {"DIRECT", "INDIRECT", "COLOR"})
            results.append({k: dif[k] + emit[k] for k in dif})
        return results
    finally:
        for o in objects:
            ca = o.data.color_attributes
            if ATTR in ca:
                ca.remove(ca[ATTR])
            if saved_colour[o.name] is not None and saved_colour[o.name] in ca:
                ca.active_color_name = saved_colour[o.name]
        for k, val in saved_cycles.items():
            setattr(c, k, val)
        scene.render.engine = saved_engine
        for o in view_layer.objects:
            o.select_set(saved_select.get(o.name, False))
        view_layer.objects.active = saved_active
        scene.frame_set(saved_frame[0], subframe=saved_frame[1])


def addon_bake(objects: Sequence[bpy.types.Object], frames: Sequence[int], quality: str) -> dict[int, dict[str, np.ndarray]]:
    """The add-on's bake of frames min..max at ``quality``, per frame and object, per vertex (V, 3).

    The bake settings it sets (quality, frame range) are put back afterwards; the bake stays.
    """
    scene = bpy.context.scene
    saved_frame = (scene.frame_current, scene.frame_subframe)
    st = scene.sthr
    keys = ("quality", "use_scene_frame_range", "frame_start", "frame_end")
    saved = {k: getattr(st, k) for k in keys}
    out: dict[int, dict[str, np.ndarray]] = {}
    try:
        st.quality = quality
        st.use_scene_frame_range = False
        st.frame_start, st.frame_end = min(frames), max(frames)
        if bpy.ops.sthr.bake() != {"FINISHED"}:
            raise RuntimeError(f"the add-on's bake did not finish: {st.report}")
        for f in frames:
            scene.frame_set(f)
            dg = bpy.context.evaluated_depsgraph_get()
            out[f] = {}
            for o in objects:
                me = o.evaluated_get(dg).data
                a = me.attributes["sthr_radiance"]
                buf = np.empty(len(a.data) * 4, np.float32)
                a.data.foreach_get("color", buf)
                rgb = buf.reshape(-1, 4)[:, :3].astype(np.float64)
                out[f][o.name] = _per_vertex(me, rgb) if a.domain == "CORNER" else rgb
    finally:
        for k, val in saved.items():
            setattr(st, k, val)
        scene.frame_set(saved_frame[0], subframe=saved_frame[1])
    return out


def compare(row: Row | str, spp: int, quality: str, seeds: tuple[int, int] = (1, 2)) -> list[Result]:
    """Build ``row`` in the current (empty) scene, bake it both ways, and compare per object and frame."""
    r = ROWS[row] if isinstance(row, str) else row
    built = r.build()
    objects = [bpy.data.objects[n] for n in built.objects]
    eps = QUALITY_PRESETS[quality]
    ours = addon_bake(objects, built.frames, quality)
    results = []
    for f in built.frames:
        c1, c2 = cycles_bake(objects, f, spp, seeds)
        for o in objects:
            a, x1, x2 = ours[f][o.name], c1[o.name], c2[o.name]
            ref = 0.5 * (x1 + x2)
            m_ref, m_ours = float(ref.mean()), float(a.mean())
            d = (x1 - x2).mean(axis=1)  # per vertex, over RGB
            results.append(
                Result(
                    row=r.name,
                    frame=f,
                    object=o.name,
                    cycles_mean=m_ref,
                    addon_mean=m_ours,
                    ratio=m_ours / m_ref if m_ref > 0 else math.nan,
                    l1=float(np.abs(a - ref).sum() / max(np.abs(ref).sum(), 1e-12)),
                    sigma_pair=abs(float(x1.mean()) - float(x2.mean())) / math.sqrt(2.0),
                    sigma_vertex=float(np.sqrt((d**2 / 2.0).sum()) / len(d)),
                    l1_noise=float(np.abs(x1 - x2).sum() / max(2.0 * np.abs(ref).sum(), 1e-12)),
                    spp=spp,
                    threshold=eps,
                )
            )
    return results


def table(results: Sequence[Result]) -> str:
    """A Markdown table of results."""
    lines = [
        "| row | frame | object | Cycles mean | add-on mean | ratio | L1 | Cycles' L1 | σ (Cycles mean) | tolerance | within |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for x in results:
        lines.append(
            f"| {x.row} | {x.frame} | {x.object} | {x.cycles_mean:.4f} | {x.addon_mean:.4f} | {x.ratio:.3f} | "
            f"{x.l1:.3f} | {x.l1_noise:.3f} | {x.sigma:.4f} | {x.tolerance:.3f} | {'yes' if x.within_tolerance else 'no'} |"
        )
    return "\n".join(lines)
