"""The scene's World as a light (no writes to Blender data): its background colour × strength
per frame (keyframes followed), an environment texture through its average, and the checks
that the bake has a light source at all.  Used by :mod:`.export`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core.scene import ExportedScene
from . import compat

__all__ = ["World", "check_light_sources", "read_world"]


@dataclass
class World:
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


def read_world(scene: bpy.types.Scene) -> World | None:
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
        return World(world.name, lambda: (np.array(world.color[:3], dtype=np.float64), 1.0))
    nt = world.node_tree
    out = nt.get_output_node("CYCLES") or nt.get_output_node("ALL")
    if out is None or not out.inputs["Surface"].is_linked:
        return World(world.name, None, "its output has no surface shader")
    node = out.inputs["Surface"].links[0].from_node
    if node.bl_idname != "ShaderNodeBackground":
        return World(world.name, None, f"its surface is a {node.bl_idname}, not a Background node")
    colour_in, strength_in = node.inputs["Color"], node.inputs["Strength"]
    notes: list[str] = []
    if strength_in.is_linked:
        src = strength_in.links[0].from_node
        if src.bl_idname != "ShaderNodeValue":
            return World(world.name, None, f"its Strength is driven by a {src.bl_idname}")
        value_out = src.outputs[0]

        def strength() -> float:
            return float(value_out.default_value)
    else:

        def strength() -> float:
            return float(strength_in.default_value)

    if not colour_in.is_linked:
        return World(world.name, lambda: (np.array(colour_in.default_value[:3], dtype=np.float64), strength()))
    src = colour_in.links[0].from_node
    if src.bl_idname == "ShaderNodeRGB":
        rgb_out = src.outputs[0]
        return World(world.name, lambda: (np.array(rgb_out.default_value[:3], dtype=np.float64), strength()))
    if src.bl_idname == "ShaderNodeTexEnvironment":
        if src.image is None:
            return World(world.name, None, "its Environment Texture has no image")
        mean, how = _image_mean(src.image, src.projection)
        if mean is None:
            return World(world.name, None, how)
        notes.append(
            f"the world '{world.name}' is baked as a uniform sky of its image '{src.image.name}' averaged"
            f" (mean linear colour {np.round(mean, 4).tolist()}{how}): its light has no direction"
        )
        return World(world.name, lambda: (mean.copy(), strength()), notes=notes)
    if src.bl_idname == "ShaderNodeTexSky":
        return World(world.name, None, "a Sky Texture is not supported")
    return World(world.name, None, f"its Color is driven by a {src.bl_idname}")


def _world_emits_now(world: World, scene: bpy.types.Scene) -> bool:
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


def check_light_sources(scene: bpy.types.Scene, out: ExportedScene, world: World | None) -> None:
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

