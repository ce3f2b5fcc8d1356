"""The modal (UI) path of the Bake operator, driven by hand.

The bpy module has no event loop, so Blender never calls ``modal()`` here.  These tests call the
operator's methods on a stand-in ``self`` with a fake job and fake events, using the real
window manager (timers and progress calls work headless, they just draw nothing).
"""

from __future__ import annotations

import types

import bpy
import numpy as np
from blender_helpers import box_arrays, mesh_object, snapshot

from space_time_radiosity import operators
from space_time_radiosity.blender import bake_back, export
from space_time_radiosity.properties import bake_settings


class _Cancelled(Exception):
    pass


FAKE_STHR = types.SimpleNamespace(Error=RuntimeError, CancelledError=_Cancelled)


class _Solution:
    def __init__(self, frames: int, corners: int):
        self.values = np.full((frames, corners, 3), 0.5, np.float32)
        self.stats = {"method": "fake"}

    def corner_radiance(self, _i: int) -> np.ndarray:
        return self.values


class _Job:
    def __init__(self, solution: _Solution):
        self.solution, self.progress, self.message, self.done, self.cancelled = solution, 0.0, "refine", False, False

    def cancel(self) -> None:
        self.cancelled = True

    def result(self):
        if self.cancelled:
            raise _Cancelled("cancelled")
        return self.solution


class _Op:
    """Stand-in for the operator instance: the real methods, a recording ``report``."""

    _finish = operators.STHR_OT_bake._finish
    _status = operators.STHR_OT_bake._status
    _end_modal = operators.STHR_OT_bake._end_modal
    modal = operators.STHR_OT_bake.modal
    _modal = operators.STHR_OT_bake._modal

    def __init__(self, context: bpy.types.Context):
        scene = context.scene
        scene.frame_start, scene.frame_end = 1, 3
        v, sizes, idx = box_arrays(1.0, 1, inward=False)
        mesh_object("Box", v, sizes, idx)
        settings = bake_settings(scene)
        exported = export.export_scene(context, settings)
        self._prepared = operators._PreparedBake(FAKE_STHR, settings, exported, {"Box": 0}, None, None)
        self._prepared.timings["export_s"] = 0.0
        self._job = _Job(_Solution(3, len(idx)))
        self._t_solve = __import__("time").perf_counter()
        self._cancelled = False
        self._timer = context.window_manager.event_timer_add(0.1, window=context.window)
        context.window_manager.progress_begin(0, 100)
        operators.STHR_OT_bake._running = True
        self.reports: list[tuple[set[str], str]] = []

    def report(self, kind: set[str], message: str) -> None:
        self.reports.append((kind, message))


def _event(kind: str, value: str = "NOTHING"):
    return types.SimpleNamespace(type=kind, value=value)


def test_modal_bake_polls_then_bakes_back(empty_scene):
    op = _Op(bpy.context)
    assert not operators.STHR_OT_bake.poll(bpy.context)  # one bake at a time
    op._job.progress = 0.4
    assert op.modal(bpy.context, _event("TIMER")) == {"PASS_THROUGH"}
    assert op.modal(bpy.context, _event("MOUSEMOVE")) == {"PASS_THROUGH"}
    op._job.done = True
    assert op.modal(bpy.context, _event("TIMER")) == {"FINISHED"}
    assert operators.STHR_OT_bake._running is False
    assert bake_back.has_bake()
    assert any("Baked 1 objects" in msg for _kind, msg in op.reports)


def test_modal_escape_cancels_and_changes_nothing(empty_scene):
    op = _Op(bpy.context)
    before = snapshot()
    assert op.modal(bpy.context, _event("ESC", "PRESS")) == {"RUNNING_MODAL"}
    assert op._job.cancelled
    op._job.done = True
    assert op.modal(bpy.context, _event("TIMER")) == {"CANCELLED"}
    assert operators.STHR_OT_bake._running is False
    assert snapshot() == before
    assert not bake_back.has_bake()


def test_modal_error_ends_the_bake(empty_scene):
    op = _Op(bpy.context)
    before = snapshot()

    def broken():
        raise RuntimeError("solver exploded")

    op._job.result = broken
    op._job.done = True
    assert op.modal(bpy.context, _event("TIMER")) == {"CANCELLED"}
    assert operators.STHR_OT_bake._running is False
    assert any("solver exploded" in msg for _kind, msg in op.reports)
    assert snapshot() == before
