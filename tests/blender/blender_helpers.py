"""Scene builders and snapshots shared by the Blender tests and examples."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import bpy
import numpy as np

from space_time_radiosity.blender import compat


def clear_scene() -> None:
    """Delete every object and every data-block a test could compare, and take the startup
    file's world (a dim grey sky, baked as a light) off every scene: a test that wants one
    sets it."""
    for scene in bpy.data.scenes:
        scene.world = None
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    for coll in (
        bpy.data.meshes,
        bpy.data.materials,
        bpy.data.lights,
        bpy.data.cameras,
        bpy.data.actions,
        bpy.data.node_groups,
        bpy.data.images,
    ):
        for idb in list(coll):
            if idb.users == 0 or coll is not bpy.data.images:
                coll.remove(idb)


def diffuse_material(
    name: str,
    color: Sequence[float],
    emission: Sequence[float] = (0, 0, 0),
    strength: float = 0.0,
    principled: bool = True,
) -> bpy.types.Material:
    """A Principled (or Diffuse) BSDF material with the given base colour and emission."""
    mat = bpy.data.materials.new(name)
    nt = compat.node_tree(mat)
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    if principled:
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.inputs["Base Color"].default_value = (*color, 1.0)
        bsdf.inputs["Emission Color"].default_value = (*emission, 1.0)
        bsdf.inputs["Emission Strength"].default_value = strength
        bsdf.inputs["Specular IOR Level"].default_value = 0.0
        nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    else:
        bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Color"].default_value = (*color, 1.0)
        nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def node_material(name: str) -> tuple[bpy.types.Material, bpy.types.NodeTree, bpy.types.Node]:
    """A material with an empty node tree but its Material Output: (material, tree, output)."""
    mat = bpy.data.materials.new(name)
    nt = compat.node_tree(mat)
    nt.nodes.clear()
    return mat, nt, nt.nodes.new("ShaderNodeOutputMaterial")


def add_shader_panel(
    name: str, rho: float, colour: Sequence[float], strength: float
) -> tuple[bpy.types.Material, bpy.types.Node]:
    """The usual glowing panel: Diffuse BSDF (ρ) + Emission (colour × strength) through an Add
    Shader; returns the material and its Emission node."""
    mat, nt, out = node_material(name)
    d = nt.nodes.new("ShaderNodeBsdfDiffuse")
    d.inputs["Color"].default_value = (rho, rho, rho, 1.0)
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (*colour, 1.0)
    e.inputs["Strength"].default_value = strength
    add = nt.nodes.new("ShaderNodeAddShader")
    nt.links.new(d.outputs[0], add.inputs[0])
    nt.links.new(e.outputs[0], add.inputs[1])
    nt.links.new(add.outputs[0], out.inputs["Surface"])
    return mat, e


def grid_box(name: str, size: float = 1.0, divisions: int = 1, inward: bool = False) -> bpy.types.Object:
    """An axis-aligned cube of edge ``size`` centred on the origin, each side a d×d quad grid.

    With ``inward`` the faces point into the box (a closed room).
    """
    d = divisions
    verts: list[tuple[float, float, float]] = []
    faces: list[tuple[int, ...]] = []
    h = size / 2
    lin = np.linspace(-h, h, d + 1)
    # For each axis and sign, a grid on the plane axis = sign*h with outward normal sign*e_axis.
    for axis in range(3):
        u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
        for sign in (1.0, -1.0):
            base = len(verts)
            for j in range(d + 1):
                for i in range(d + 1):
                    p = [0.0, 0.0, 0.0]
                    p[axis] = sign * h
                    p[u_ax] = lin[i]
                    p[v_ax] = lin[j]
                    verts.append(tuple(p))
            for j in range(d):
                for i in range(d):
                    a = base + j * (d + 1) + i
                    quad = (a, a + 1, a + d + 2, a + d + 1)  # CCW around +axis (u × v = axis)
                    outward = quad if sign > 0 else quad[::-1]
                    faces.append(outward[::-1] if inward else outward)
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.validate()
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    # Merge the duplicated edge vertices so the box is one closed surface.
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(me)
    bmesh.ops.remove_doubles(bm, verts=bm.verts, dist=1e-6)
    bm.to_mesh(me)
    bm.free()
    return ob


def snapshot() -> dict[str, Any]:
    """Everything a bake could add or change, as comparable plain values."""
    snap: dict[str, Any] = {
        "objects": sorted(o.name for o in bpy.data.objects),
        "meshes": sorted(m.name for m in bpy.data.meshes),
        "materials": sorted(m.name for m in bpy.data.materials),
        "actions": sorted(a.name for a in bpy.data.actions),
        "node_groups": sorted(g.name for g in bpy.data.node_groups),
        "images": sorted(i.name for i in bpy.data.images),
        "frame": (bpy.context.scene.frame_current, bpy.context.scene.frame_subframe),
    }
    for me in bpy.data.meshes:
        snap[f"mesh:{me.name}:attributes"] = sorted((a.name, a.domain, a.data_type) for a in me.attributes)
        snap[f"mesh:{me.name}:active_color"] = me.color_attributes.active_color_name
        snap[f"mesh:{me.name}:materials"] = [m.name if m else None for m in me.materials]
    for ob in bpy.data.objects:
        snap[f"object:{ob.name}:modifiers"] = [(m.name, m.type) for m in ob.modifiers]
        snap[f"object:{ob.name}:props"] = sorted(ob.keys())
        snap[f"object:{ob.name}:slots"] = [(s.link, s.material.name if s.material else None) for s in ob.material_slots]
        snap[f"object:{ob.name}:matrix"] = [tuple(r) for r in ob.matrix_world]
    return snap


def read_radiance(ob: bpy.types.Object, frame: int, attr: str = "sthr_radiance") -> np.ndarray:
    """The baked corner colours (L, 3) of ``ob``'s evaluated mesh at ``frame``."""
    scene = bpy.context.scene
    scene.frame_set(frame)
    dg = bpy.context.evaluated_depsgraph_get()
    ob_eval = ob.evaluated_get(dg)
    me = ob_eval.data
    a = me.attributes[attr]
    assert a.domain == "CORNER"
    buf = np.empty(len(me.loops) * 4, np.float32)
    a.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3].copy()


def box_arrays(size: float, divisions: int, inward: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (V, 3) float32, face sizes and face indices of a closed d×d-per-side cube.

    Shared vertices are merged, so the box is one closed surface; faces are quads, outward
    (or inward) facing, in a fixed order.
    """
    d = divisions
    h = size / 2
    lin = np.linspace(-h, h, d + 1)
    key: dict[tuple[float, float, float], int] = {}
    verts: list[tuple[float, float, float]] = []
    faces: list[list[int]] = []

    def vid(p: list[float]) -> int:
        k = tuple(round(c, 9) for c in p)
        if k not in key:
            key[k] = len(verts)
            verts.append(k)
        return key[k]

    for axis in range(3):
        u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
        for sign in (1.0, -1.0):
            for j in range(d):
                for i in range(d):
                    quad = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):  # CCW around +axis
                        p = [0.0, 0.0, 0.0]
                        p[axis] = sign * h
                        p[u_ax] = lin[i + di]
                        p[v_ax] = lin[j + dj]
                        quad.append(vid(p))
                    outward = quad if sign > 0 else quad[::-1]
                    faces.append(outward[::-1] if inward else outward)
    v = np.array(verts, dtype=np.float32)
    return v, np.full(len(faces), 4, np.uint32), np.array(faces, np.uint32).ravel()


def mesh_object(name: str, verts: np.ndarray, sizes: np.ndarray, indices: np.ndarray) -> bpy.types.Object:
    """A mesh object from arrays whose loops are exactly ``indices`` in order."""
    starts = np.cumsum(sizes) - sizes
    faces = [indices[s : s + n].tolist() for s, n in zip(starts, sizes)]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    loops = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", loops)
    assert np.array_equal(loops, indices), "Blender reordered the loops"
    return ob


def keyframe_path(ob: bpy.types.Object, frames: Sequence[int], locations: np.ndarray) -> None:
    """Key ``ob.location`` at every frame (constant interpolation, so integer frames are exact)."""
    for f, loc in zip(frames, locations):
        ob.location = tuple(float(c) for c in loc)
        ob.keyframe_insert("location", frame=f)
    for fc in compat.action_fcurves(ob.animation_data):
        for kp in fc.keyframe_points:
            kp.interpolation = "CONSTANT"


def render_mean(path: str, frame: int) -> float:
    """Render ``frame`` with the scene's camera to an EXR and return its mean RGB value."""
    scene = bpy.context.scene
    scene.frame_set(frame)
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    img.colorspace_settings.name = "Non-Color"
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return float(px.reshape(-1, 4)[:, :3].mean())
