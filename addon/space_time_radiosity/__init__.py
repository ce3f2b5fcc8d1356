"""Space-Time Radiosity: bake animated diffuse global illumination (extension and legacy add-on)."""

bl_info = {
    "name": "Space-Time Radiosity",
    "author": "sthr developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "Properties > Render > Space-Time Radiosity",
    "description": "Bake animated diffuse global illumination to per-corner colour animation",
    "category": "Render",
}

from . import operators, properties, ui  # noqa: E402

_modules = (properties, operators, ui)


def register() -> None:
    """Register the add-on's classes and the ``Scene.sthr`` settings."""
    for module in _modules:
        module.register()


def unregister() -> None:
    """Unregister everything :func:`register` registered."""
    for module in reversed(_modules):
        module.unregister()
