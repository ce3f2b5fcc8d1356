"""Output paths of a bake (no bpy): one rule for the bake folder and the USD file, and a check
that a folder can be written, run before the solve.

The rule: an absolute path is used as it is; a relative one — Blender's ``//`` prefix, or a
plain relative path such as ``sthr_bake`` — is relative to the folder of the .blend, so it
needs a saved .blend ("save the .blend first").  A plain relative path is never taken relative
to the process's working directory: files written there would not be found again once the
.blend is saved somewhere else.
"""

from __future__ import annotations

import os
import tempfile

from .scene import ExportError

__all__ = ["check_writable_folder", "resolve_output_path"]


def resolve_output_path(path: str, blend_filepath: str, what: str) -> str:
    """Absolute, normalised form of ``path`` (a Blender path) for the .blend at
    ``blend_filepath`` ("" when unsaved).  ``what`` names the path in messages."""
    if not path.strip():
        raise ExportError(f"the {what} needs a path")
    if path.startswith("//"):
        rel = path[2:]
    elif os.path.isabs(path):
        return os.path.normpath(path)
    else:
        rel = path
    if not blend_filepath:
        raise ExportError(
            f"save the .blend first: the {what} '{path}' is relative to the .blend's folder "
            "(or give an absolute path)"
        )
    return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(blend_filepath)), rel))


def _os_message(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_writable_folder(folder: str, what: str) -> None:
    """Raise :class:`ExportError` with the cause unless files can be created in ``folder``.

    The folder (and any missing parent) is created to try, then removed again if it was
    created here, so a failed or cancelled bake leaves the disk as it was.
    """
    created: list[str] = []
    probe = folder
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        created.append(probe)
        probe = parent
    if os.path.exists(probe) and not os.path.isdir(probe):
        raise ExportError(f"the {what} '{folder}' cannot be created: '{probe}' is a file, not a folder")
    try:
        for d in reversed(created):
            os.mkdir(d)
        fd, name = tempfile.mkstemp(prefix=".sthr-write-test-", dir=folder)
        os.close(fd)
        os.remove(name)
    except OSError as exc:
        raise ExportError(f"cannot write to the {what} '{folder}': {_os_message(exc)}") from exc
    finally:
        for d in created:
            try:
                os.rmdir(d)
            except OSError:
                pass
