"""All bpy-dependent code: scene export (``export``) and writing results back (``bake_back``)."""
