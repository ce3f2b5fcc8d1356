"""Blender-free logic of the add-on.

Everything here works on plain Python values and numpy arrays so that it can be unit-tested
without Blender: unit conversion of Blender lights (``units``), the mapping of the panel's
settings to ``sthr.Settings`` keyword arguments (``settings``), the mesh layout that keeps the
solver's corners mapped to Blender's loops (``mesh``), and the exported-scene data model that is
handed to the solver (``scene``).
"""
