"""Operators: Bake Space-Time Radiosity and Clear Bake.

The bake runs in three stages on the main thread and one off it:

1. *export* (``blender.export``): Blender data → numpy arrays, then ``sthr.Scene``;
2. *solve*: ``sthr.solve_async`` runs the solver on its own threads (the GIL is released);
3. *bake-back* (``blender.bake_back``): the solution → colour animation.

Under ``bpy.app.background`` (``blender -b`` or the ``bpy`` module), or without a window, the
operator waits for the job synchronously; :func:`request_cancel` (or Ctrl-C) cancels it.  In the
UI it runs modally: a timer polls the job, the status bar shows progress, Esc cancels.  Nothing
is written to the .blend before the solve has succeeded, so a failed or cancelled bake changes
nothing.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import bpy

from .blender import compat
from .core import report
from .core.lightmap import LightmapSettings, header_for
from .core.scene import ExportedScene, ExportError, build_solver_scene
from .core.settings import BakeSettings
from .native import load_sthr

__all__ = ["STHR_OT_bake", "STHR_OT_clear_bake", "classes", "last_bake", "last_solution", "request_cancel"]

#: Timings and counts of the last successful bake (seconds): export_s, solve_s, bake_back_s, …
last_bake: dict[str, Any] = {}
#: The last successful bake's ``sthr.Solution`` and solver object index by Blender object name
#: (for scripts and tests: ``solution.radiance_at``, ``write_lightmaps``); cleared by Clear Bake.
last_solution: dict[str, Any] = {}

_cancel_event = threading.Event()
_POLL_INTERVAL_S = 0.02
_MAX_WARNINGS = 5


def request_cancel() -> None:
    """Ask a running (or the next) synchronous bake to cancel; safe from any thread."""
    _cancel_event.set()


@dataclass
class _PreparedBake:
    """A bake between export and bake-back."""

    sthr: ModuleType
    settings: BakeSettings
    exported: ExportedScene
    indices: dict[str, int]
    solver_scene: Any
    solver_settings: Any
    lightmap: LightmapSettings | None = None
    usd_path: str | None = None
    timings: dict[str, float] = field(default_factory=dict)


def _prepare(context: bpy.types.Context) -> _PreparedBake:
    """Export the scene, build the solver's input and check every output condition (raises on
    any problem), so that nothing can fail for a reason known before the solve after it."""
    from .blender import bake_back, export
    from .properties import bake_settings

    t0 = time.perf_counter()
    settings = bake_settings(context.scene)
    try:
        settings.validate()
    except ValueError as exc:
        raise ExportError(str(exc)) from exc
    try:
        sthr_early: ModuleType | None = load_sthr()
    except ImportError:
        sthr_early = None  # reported below, after the scene checks
    if sthr_early is not None:
        # The export's per-frame arrays, before they are allocated (the solver checks its own).
        sthr_early.check_frame_memory(
            settings.frame_count,
            export.bytes_per_frame(context, settings),
            "the export's transforms and the baked colours",
        )
    exported = export.export_scene(context, settings)
    exported.validate()
    bake_back.check_playback_size(exported)  # before the solve, not after it
    sthr = load_sthr()
    solver_scene, indices = build_solver_scene(exported, sthr)
    # The solver's checks (typed errors) now rather than from the job, and its warnings
    # (skipped faces, duplicates, nothing emitting), naming the objects.
    exported.warnings.extend(solver_scene.validate()["warnings"])
    solver_settings = sthr.Settings(**settings.solver_kwargs())
    lightmap = None
    if context.scene.sthr.bake_lightmaps:
        from .blender import lightmaps
        from .properties import lightmap_settings

        lightmap = lightmap_settings(context.scene)
        try:
            lightmap.validate()
        except ValueError as exc:
            raise ExportError(str(exc)) from exc
        lightmaps.check_outputs(exported, lightmap)
    usd_path = None
    if context.scene.sthr.export_usd:
        from .blender import usd

        usd_path = usd.output_path(context.scene.sthr.usd_filepath)
    prepared = _PreparedBake(
        sthr, settings, exported, indices, solver_scene, solver_settings, lightmap, usd_path
    )
    prepared.timings["export_s"] = time.perf_counter() - t0
    return prepared


def _bake_back(prepared: _PreparedBake, solution: Any, display: bool) -> dict[str, Any]:
    """Write the solution into Blender and return the bake summary."""
    from .blender import bake_back

    from .blender import lightmaps

    t0 = time.perf_counter()
    written = None
    if prepared.lightmap is not None:
        header = header_for(
            dict(prepared.solver_settings.to_dict()),
            prepared.lightmap,
            prepared.exported.frame_start,
            prepared.exported.frame_count,
        )
        written = lightmaps.write_all(prepared.exported, solution, prepared.indices, prepared.lightmap, header)
        prepared.timings["lightmaps_s"] = time.perf_counter() - t0
    radiance = {name: solution.corner_radiance(i) for name, i in prepared.indices.items()}
    try:
        stats = bake_back.apply_solution(prepared.exported, radiance, display=display)
        if written is not None:
            lightmaps.install(written, bpy.context.scene.sthr.lightmap_mode)
    except BaseException:
        if written is not None:
            lightmaps.remove_uv_maps(written.created_uv, written.uv_map)
        raise
    prepared.timings["bake_back_s"] = time.perf_counter() - t0
    summary: dict[str, Any] = dict(prepared.timings)
    summary.update(objects=stats.objects, corners=stats.corners, frames=stats.frames, holder_bytes=stats.holder_bytes)
    if written is not None:
        summary["lightmaps"] = {
            name: {"files": files, "resolution": written.resolution[name], "texels": written.texels[name]}
            for name, files in written.files.items()
        }
    if prepared.usd_path is not None:
        from .blender import usd

        t1 = time.perf_counter()
        try:
            summary["usd"] = usd.export_usd(bpy.context, prepared.usd_path)
        except Exception as exc:  # the bake itself succeeded; report the export separately
            summary["usd_error"] = str(exc)
        summary["usd_s"] = time.perf_counter() - t1
    try:
        summary["solver_stats"] = dict(solution.stats)
    except Exception:  # statistics are informative only
        summary["solver_stats"] = {}
    return summary


def _summary_text(summary: dict[str, Any]) -> str:
    text = (
        f"Baked {summary['objects']} objects, {summary['corners']} corners × {summary['frames']} frames "
        f"(export {summary['export_s']:.2f} s, solve {summary['solve_s']:.2f} s, "
        f"bake-back {summary['bake_back_s']:.2f} s)"
    )
    groups = report.group(summary.get("warnings", []))
    if groups:
        names = ", ".join(s for s, _ in groups[:4]) + (", …" if len(groups) > 4 else "")
        text += f"; approximated or left out: {names} (Bake Report in the Space-Time Radiosity panel)"
    return text


def _error_types(sthr: ModuleType | None) -> tuple[type[BaseException], ...]:
    types: list[type[BaseException]] = [ExportError, ImportError, ValueError]
    if sthr is not None and hasattr(sthr, "Error"):
        types.append(sthr.Error)
    return tuple(types)


class STHR_OT_bake(bpy.types.Operator):
    """Solve space-time radiosity over the frame range and bake it to per-corner colour animation"""

    bl_idname = "sthr.bake"
    bl_label = "Bake Space-Time Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    _running = False  # one modal bake at a time

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and not STHR_OT_bake._running

    # -- shared ------------------------------------------------------------------------------

    def _start(self, context: bpy.types.Context) -> bool:
        """Export and start the job; report and return False on failure."""
        self._prepared: _PreparedBake | None = None
        sthr = None
        try:
            try:
                sthr = load_sthr()
            except ImportError:
                sthr = None  # reported by _prepare after the scene checks
            self._prepared = _prepare(context)
            warnings = self._prepared.exported.warnings
            for msg in warnings[:_MAX_WARNINGS]:
                self.report({"WARNING"}, f"Space-Time Radiosity: {msg}")
            if len(warnings) > _MAX_WARNINGS:
                self.report({"WARNING"}, f"Space-Time Radiosity: {len(warnings) - _MAX_WARNINGS} more warnings")
            self._t_solve = time.perf_counter()
            self._job = self._prepared.sthr.solve_async(self._prepared.solver_scene, self._prepared.solver_settings)
        except _error_types(sthr) as exc:
            self.report({"ERROR"}, f"Space-Time Radiosity: {exc}")
            return False
        return True

    def _finish(self, context: bpy.types.Context, cancelled: bool) -> set[str]:
        """Collect the job's result and bake it back (main thread)."""
        prepared = self._prepared
        assert prepared is not None
        sthr = prepared.sthr
        if cancelled:
            if not self._job.done:
                self._job.cancel()
            self.report({"WARNING"}, "Space-Time Radiosity bake cancelled; nothing was changed")
            return {"CANCELLED"}
        try:
            solution = self._job.result()
        except sthr.CancelledError:
            self.report({"WARNING"}, "Space-Time Radiosity bake cancelled; nothing was changed")
            return {"CANCELLED"}
        except _error_types(sthr) as exc:
            self.report({"ERROR"}, f"Space-Time Radiosity: {exc}")
            return {"CANCELLED"}
        prepared.timings["solve_s"] = time.perf_counter() - self._t_solve
        try:
            summary = _bake_back(prepared, solution, context.scene.sthr.display_radiosity)
        except Exception as exc:  # bake-back cleans up after itself; report and stop
            self.report({"ERROR"}, f"Space-Time Radiosity: writing the result failed: {exc}")
            return {"CANCELLED"}
        summary["warnings"] = list(prepared.exported.warnings) + report.solver_notes(summary["solver_stats"])
        context.scene.sthr.report = report.to_json(summary["warnings"])
        last_bake.clear()
        last_bake.update(summary)
        last_solution.clear()
        last_solution.update(solution=solution, indices=dict(prepared.indices))
        self.report({"INFO"}, _summary_text(summary))
        if "usd_error" in summary:
            self.report({"WARNING"}, f"Space-Time Radiosity: USD export failed: {summary['usd_error']}")
        return {"FINISHED"}

    # -- synchronous (background) ----------------------------------------------------------

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            if not self._start(context):
                return {"CANCELLED"}
            cancelled = False
            try:
                while not self._job.done:
                    if _cancel_event.is_set():
                        self._job.cancel()
                        cancelled = True
                    time.sleep(_POLL_INTERVAL_S)
            except KeyboardInterrupt:
                self._job.cancel()
                while not self._job.done:
                    time.sleep(_POLL_INTERVAL_S)
                cancelled = True
            cancelled = cancelled or _cancel_event.is_set()
            return self._finish(context, cancelled)
        finally:
            _cancel_event.clear()

    # -- modal (UI) --------------------------------------------------------------------------

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        if not self._start(context):
            return {"CANCELLED"}
        wm = context.window_manager
        self._cancelled = False
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        STHR_OT_bake._running = True
        self._status(context, "starting")
        return {"RUNNING_MODAL"}

    def _status(self, context: bpy.types.Context, text: str | None) -> None:
        if context.workspace is not None:
            context.workspace.status_text_set(text and f"Space-Time Radiosity: {text} — Esc to cancel")
        if context.area is not None:
            context.area.header_text_set(text and f"Baking Space-Time Radiosity: {text}")
        for area in context.screen.areas if context.screen else ():
            if area.type == "PROPERTIES":
                area.tag_redraw()

    def _end_modal(self, context: bpy.types.Context) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self._status(context, None)
        STHR_OT_bake._running = False

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        try:
            return self._modal(context, event)
        except Exception as exc:  # never leave the UI stuck in a running bake
            if not self._job.done:
                self._job.cancel()
            self._end_modal(context)
            self.report({"ERROR"}, f"Space-Time Radiosity: {exc}")
            return {"CANCELLED"}

    def _modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if event.type == "ESC" and event.value == "PRESS" and not self._cancelled:
            self._cancelled = True
            self._job.cancel()
            self._status(context, "cancelling")
            return {"RUNNING_MODAL"}
        if event.type == "TIMER":
            if self._job.done:
                self._end_modal(context)
                return self._finish(context, self._cancelled)
            progress = float(self._job.progress)
            context.window_manager.progress_update(int(100 * progress))
            message = str(getattr(self._job, "message", "") or "solving")
            self._status(context, f"{message} {100 * progress:.0f}%")
        return {"PASS_THROUGH"}

    def cancel(self, context: bpy.types.Context) -> None:
        # Blender is closing the operator (e.g. the file is being closed): stop the job.
        if getattr(self, "_job", None) is not None and not self._job.done:
            self._job.cancel()
        self._end_modal(context)


class STHR_OT_clear_bake(bpy.types.Operator):
    """Remove the baked radiosity and everything the bake added"""

    bl_idname = "sthr.clear_bake"
    bl_label = "Clear Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        from .blender import bake_back

        return not STHR_OT_bake._running and bake_back.has_bake()

    def execute(self, context: bpy.types.Context) -> set[str]:
        from .blender import bake_back

        count = bake_back.clear_bake()
        last_bake.clear()
        context.scene.sthr.report = ""
        last_solution.clear()
        self.report({"INFO"}, f"Cleared the radiosity bake of {count} objects")
        return {"FINISHED"}


class STHR_OT_export_usd(bpy.types.Operator):
    """Export the scene to USD with the baked colours and lightmap sequences as time samples"""

    bl_idname = "sthr.export_usd"
    bl_label = "Export USD"
    bl_options = {"REGISTER"}

    filepath: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="File", subtype="FILE_PATH", default="", options=compat.path_options()
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and not STHR_OT_bake._running

    def execute(self, context: bpy.types.Context) -> set[str]:
        from .blender import usd

        path = self.filepath or context.scene.sthr.usd_filepath
        try:
            path = usd.output_path(path)  # the bake's rule: a relative path needs a saved .blend
        except ExportError as exc:
            self.report({"ERROR"}, f"Space-Time Radiosity: {exc}")
            return {"CANCELLED"}
        try:
            result = usd.export_usd(context, path)
        except Exception as exc:
            self.report({"ERROR"}, f"Space-Time Radiosity: USD export failed: {exc}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Exported {result['filepath']} ({len(result['objects'])} lightmapped objects)")
        return {"FINISHED"}


classes = (STHR_OT_bake, STHR_OT_clear_bake, STHR_OT_export_usd)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister() -> None:
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
