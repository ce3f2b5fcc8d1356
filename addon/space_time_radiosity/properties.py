"""Bake settings stored on the scene (``scene.sthr``)."""

from __future__ import annotations

import math

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from .blender import compat
from .core.lightmap import LightmapSettings
from .core.settings import BASIS_ORDERS, BakeSettings, order_for, threshold_for
from .core.sides import SIDE_MODES

__all__ = ["STHR_PG_settings", "classes", "register", "unregister", "bake_settings", "lightmap_settings"]


def _update_display(self: STHR_PG_settings, context: bpy.types.Context) -> None:
    from .blender import bake_back

    bake_back.set_display(self.display_radiosity)


def _update_lightmap_mode(self: STHR_PG_settings, context: bpy.types.Context) -> None:
    from .blender import lightmaps

    lightmaps.set_mode(context.scene, self.lightmap_mode)


class STHR_PG_settings(bpy.types.PropertyGroup):
    """Settings of the Space-Time Radiosity bake."""

    use_scene_frame_range: BoolProperty(  # type: ignore[valid-type]
        name="Scene Frame Range",
        description="Bake the scene's frame range",
        default=True,
    )
    frame_start: IntProperty(name="Start", description="First frame to bake", default=1)  # type: ignore[valid-type]
    frame_end: IntProperty(name="End", description="Last frame to bake", default=250)  # type: ignore[valid-type]
    time_basis: EnumProperty(  # type: ignore[valid-type]
        name="Time Basis",
        description="Order of the wavelet basis in time",
        items=[(ident, label, desc) for ident, label, desc, _order in BASIS_ORDERS],
        default="M2",
    )
    quality: EnumProperty(  # type: ignore[valid-type]
        name="Quality",
        description="Refinement threshold preset",
        items=[
            ("PREVIEW", "Preview", "Coarse and fast (threshold 0.2)"),
            ("DEFAULT", "Default", "Balanced (threshold 0.05)"),
            ("PRODUCTION", "Production", "Fine (threshold 0.01)"),
            ("CUSTOM", "Custom", "Use the threshold below"),
        ],
        default="DEFAULT",
    )
    threshold: FloatProperty(  # type: ignore[valid-type]
        name="Threshold",
        description="Refinement threshold ε, relative to the scene's radiance scale",
        default=0.05,
        min=1e-5,
        max=10.0,
        precision=4,
    )
    smoothing_angle: FloatProperty(  # type: ignore[valid-type]
        name="Smoothing Angle",
        description="Corners of faces whose normals differ by less than this are averaged",
        subtype="ANGLE",
        default=math.radians(30.0),
        min=0.0,
        max=math.pi,
    )
    final_gather: BoolProperty(  # type: ignore[valid-type]
        name="Final Gather",
        description=(
            "Compute each vertex colour at the vertex itself from the solution's links, like a "
            "Cycles vertex bake: sharp shadow and spot-cone edges, room corners and contact "
            "edges, and the light of grouped (clustered) surfaces read at the vertex. Up to "
            "five times the bake time; on faces with "
            "only four corners the face's mean is not kept"
        ),
        default=True,
    )
    object_source: EnumProperty(  # type: ignore[valid-type]
        name="Objects",
        description="Which objects take part in the bake",
        items=[
            ("VISIBLE", "All Visible", "Every visible mesh object"),
            ("COLLECTION", "Collection", "The mesh objects of one collection"),
        ],
        default="VISIBLE",
    )
    collection: PointerProperty(  # type: ignore[valid-type]
        name="Collection", description="Collection whose mesh objects are baked", type=bpy.types.Collection
    )
    surfaces: EnumProperty(  # type: ignore[valid-type]
        name="Surfaces",
        description=(
            "Which side of each surface receives light. A Cycles render shades the side the "
            "camera sees; the bake keeps one colour per face corner, so each mesh is given the "
            "side the light reaches"
        ),
        items=list(SIDE_MODES),
        default="AUTO",
    )
    threads: IntProperty(  # type: ignore[valid-type]
        name="Threads", description="Solver threads (0 = all cores)", default=0, min=0, max=1024
    )
    display_radiosity: BoolProperty(  # type: ignore[valid-type]
        name="Display Radiosity",
        description="Show the baked radiance through an emission material instead of the objects' materials",
        default=False,
        update=_update_display,
    )
    bake_lightmaps: BoolProperty(  # type: ignore[valid-type]
        name="EXR Lightmaps",
        description="Also bake an EXR lightmap movie per object (an image sequence in the bake folder)",
        default=False,
    )
    lightmap_uv: StringProperty(  # type: ignore[valid-type]
        name="Lightmap UV Map",
        description="UV map the lightmaps use; created with Lightmap Pack where a mesh lacks it",
        default="sthr_lightmap",
    )
    texel_density: FloatProperty(  # type: ignore[valid-type]
        name="Texel Density",
        description="Lightmap texels per metre of surface",
        default=32.0,
        min=0.01,
        soft_max=1024.0,
    )
    lightmap_min_resolution: IntProperty(  # type: ignore[valid-type]
        name="Min Resolution", description="Smallest lightmap side", default=16, min=1, max=16384
    )
    lightmap_max_resolution: IntProperty(  # type: ignore[valid-type]
        name="Max Resolution", description="Largest lightmap side", default=1024, min=1, max=16384
    )
    lightmap_margin: IntProperty(  # type: ignore[valid-type]
        name="Margin", description="Gutter texels dilated around each UV island", default=2, min=0, max=64
    )
    bake_folder: StringProperty(  # type: ignore[valid-type]
        name="Bake Folder",
        description="Folder of the EXR sequences (// = beside the .blend)",
        default="//sthr_bake",
        subtype="DIR_PATH",
        options=compat.path_options(),
    )
    lightmap_mode: EnumProperty(  # type: ignore[valid-type]
        name="Lightmaps",
        description="How baked lightmaps are used by the objects' materials",
        items=[
            ("ORIGINAL", "Original", "The objects' own materials"),
            ("DISPLAY", "Display", "Show the baked radiance (emission)"),
            (
                "FINAL_GATHER",
                "Final Gather",
                "Cycles: camera rays see the original materials, all other rays the baked radiance",
            ),
        ],
        default="ORIGINAL",
        update=_update_lightmap_mode,
    )
    export_usd: BoolProperty(  # type: ignore[valid-type]
        name="Export USD",
        description="Export the scene to USD after the bake (time-sampled colours and lightmap files)",
        default=False,
    )
    usd_filepath: StringProperty(  # type: ignore[valid-type]
        name="USD File",
        description="Where the USD export goes",
        default="//sthr_bake/scene.usdc",
        subtype="FILE_PATH",
        options=compat.path_options(),
    )
    report: StringProperty(  # type: ignore[valid-type]
        name="Bake Report",
        description="What the last bake approximated or left out, by object (core.report, JSON)",
        default="",
        options={"HIDDEN"},
    )


def bake_settings(scene: bpy.types.Scene) -> BakeSettings:
    """The scene's settings as a plain :class:`BakeSettings`."""
    p = scene.sthr
    if p.use_scene_frame_range:
        start, end = scene.frame_start, scene.frame_end
    else:
        start, end = p.frame_start, p.frame_end
    collection = None
    if p.object_source == "COLLECTION":
        collection = p.collection.name if p.collection is not None else ""
    return BakeSettings(
        frame_start=start,
        frame_end=end,
        fps=scene.render.fps / scene.render.fps_base,
        order=order_for(p.time_basis),
        threshold=threshold_for(p.quality, p.threshold),
        smoothing_angle=p.smoothing_angle,
        threads=p.threads,
        final_gather=p.final_gather,
        collection=collection,
        surfaces=p.surfaces,
    )


def lightmap_settings(scene: bpy.types.Scene) -> LightmapSettings:
    """The scene's lightmap settings as a plain :class:`LightmapSettings`."""
    p = scene.sthr
    return LightmapSettings(
        uv_map=p.lightmap_uv,
        texel_density=p.texel_density,
        min_resolution=p.lightmap_min_resolution,
        max_resolution=p.lightmap_max_resolution,
        margin=p.lightmap_margin,
        folder=p.bake_folder,
    )


classes = (STHR_PG_settings,)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.sthr = PointerProperty(type=STHR_PG_settings)


def unregister() -> None:
    del bpy.types.Scene.sthr
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
