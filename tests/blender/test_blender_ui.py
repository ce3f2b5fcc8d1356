"""The panel draws every setting and button (with a recording stand-in for ``UILayout``)."""

from __future__ import annotations

import bpy

from space_time_radiosity.ui import STHR_PT_bake


class _Layout:
    def __init__(self, log: list[tuple[str, str]]):
        self.log = log

    def __getattr__(self, name):  # active, scale_y, use_property_split, ... are plain attributes
        raise AttributeError(name)

    def column(self, **_kw):
        return _Layout(self.log)

    row = column

    def prop(self, data, name, **_kw):
        assert hasattr(data, name), name
        self.log.append(("prop", name))

    def operator(self, idname, **_kw):
        module, op = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), op), idname
        self.log.append(("operator", idname))

    def label(self, text="", **_kw):
        self.log.append(("label", text))


class _Panel:
    def __init__(self):
        self.log: list[tuple[str, str]] = []
        self.layout = _Layout(self.log)


def test_panel_shows_settings_and_buttons(empty_scene):
    panel = _Panel()
    empty_scene.sthr.object_source = "COLLECTION"
    STHR_PT_bake.draw(panel, bpy.context)
    props = {name for kind, name in panel.log if kind == "prop"}
    assert {
        "use_scene_frame_range",
        "frame_start",
        "frame_end",
        "time_basis",
        "quality",
        "threshold",
        "smoothing_angle",
        "final_gather",
        "object_source",
        "collection",
        "threads",
        "display_radiosity",
    } <= props
    ops = {name for kind, name in panel.log if kind == "operator"}
    assert ops == {"sthr.bake", "sthr.clear_bake"}
    assert STHR_PT_bake.bl_context == "render"
    defaults = empty_scene.sthr
    assert defaults.time_basis == "M2" and defaults.quality == "DEFAULT" and defaults.use_scene_frame_range
