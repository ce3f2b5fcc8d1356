"""The Space-Time Radiosity panel in Render properties (drawing only)."""

from __future__ import annotations

import textwrap

import bpy

__all__ = ["STHR_PT_bake", "classes", "register", "unregister"]


class STHR_PT_bake(bpy.types.Panel):
    """Settings and buttons of the space-time radiosity bake"""

    bl_label = "Space-Time Radiosity"
    bl_idname = "STHR_PT_bake"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        props = context.scene.sthr

        col = layout.column(heading="Frames")
        col.prop(props, "use_scene_frame_range")
        sub = col.column(align=True)
        sub.active = not props.use_scene_frame_range
        sub.prop(props, "frame_start")
        sub.prop(props, "frame_end")

        col = layout.column()
        col.prop(props, "time_basis")
        col.prop(props, "quality")
        sub = col.column()
        sub.active = props.quality == "CUSTOM"
        sub.prop(props, "threshold")
        col.prop(props, "smoothing_angle")
        col.prop(props, "final_gather")

        col = layout.column()
        col.prop(props, "object_source")
        if props.object_source == "COLLECTION":
            col.prop(props, "collection")
        col.prop(props, "surfaces")
        col.prop(props, "threads")

        col = layout.column(heading="Output")
        col.prop(props, "bake_lightmaps")
        sub = col.column()
        sub.active = props.bake_lightmaps
        sub.prop(props, "lightmap_uv")
        sub.prop(props, "texel_density")
        row = sub.row(align=True)
        row.prop(props, "lightmap_min_resolution", text="Min")
        row.prop(props, "lightmap_max_resolution", text="Max")
        sub.prop(props, "lightmap_margin")
        sub.prop(props, "bake_folder")
        col.prop(props, "export_usd")
        sub = col.column()
        sub.active = props.export_usd
        sub.prop(props, "usd_filepath")

        col = layout.column()
        col.scale_y = 1.4
        col.operator("sthr.bake", icon="RENDER_ANIMATION")
        row = layout.row(align=True)
        row.operator("sthr.clear_bake", icon="X")
        row.prop(props, "display_radiosity", toggle=True, icon="SHADING_RENDERED")

        layout.prop(props, "lightmap_mode", expand=True)

        from .blender import bake_back

        baked = bake_back.baked_objects()
        if baked:
            rec = baked[0][bake_back.RECORD]
            start, count = rec.get("frame_start", 0), rec.get("frame_count", 0)
            layout.label(text=f"Baked: {len(baked)} objects, frames {start}–{start + count - 1}", icon="INFO")


class STHR_PT_report(bpy.types.Panel):
    """What the last bake approximated or left out, by object"""

    bl_label = "Bake Report"
    bl_idname = "STHR_PT_report"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_parent_id = "STHR_PT_bake"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return bool(context.scene.sthr.report)

    def draw(self, context: bpy.types.Context) -> None:
        from .core import report

        groups = report.from_json(context.scene.sthr.report)
        if not groups:
            self.layout.label(text="Nothing was approximated or left out", icon="CHECKMARK")
            return
        for subject, lines in groups:
            box = self.layout.box()
            box.label(text=subject, icon="ERROR")
            col = box.column(align=True)
            for line in lines:
                for part in textwrap.wrap(line, 72):
                    col.label(text=part)


classes = (STHR_PT_bake, STHR_PT_report)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister() -> None:
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
