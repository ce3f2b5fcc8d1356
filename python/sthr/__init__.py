"""sthr — space-time hierarchical radiosity.

Bake diffuse global illumination for a whole animation at once (Damez, Holzschuch and Sillion,
"Space-Time Hierarchical Radiosity with Clustering and Higher-Order Wavelets", 2004).

Typical use::

    import numpy as np
    import sthr

    scene = sthr.Scene(frame_start=1, frame_count=48, fps=24.0)
    scene.add_object("Box", vertices, face_sizes, face_indices,
                     reflectance, emission, world_from_object)
    scene.add_point_light("Lamp", position=(0, 0, 2), color=(1, 1, 1), intensity=100.0)
    solution = sthr.solve(scene, sthr.Settings.preview(),
                          progress=lambda f, msg: print(f"{f:5.1%} {msg}"))
    rgb = solution.corner_radiance(0)        # (frames, corners, 3) float32

or, without blocking (e.g. from a Blender modal operator)::

    job = sthr.solve_async(scene, settings)
    ...  job.progress, job.message, job.done, job.cancel()
    solution = job.result()

Radiometric units: emission is radiance (W·sr⁻¹·m⁻²), point/spot intensity W/sr, sun
intensity W/m², environment (sky) colour × intensity radiance W·sr⁻¹·m⁻²; results are
outgoing radiance.
"""

from ._sthr import (
    CancelledError,
    Error,
    InvalidSceneError,
    InvalidSettingsError,
    Job,
    MemoryBudgetError,
    Scene,
    SceneIOError,
    Settings,
    Solution,
    __version__,
    check_frame_memory,
    solve,
    solve_async,
)

__all__ = [
    "CancelledError",
    "Error",
    "InvalidSceneError",
    "InvalidSettingsError",
    "Job",
    "MemoryBudgetError",
    "Scene",
    "SceneIOError",
    "Settings",
    "Solution",
    "__version__",
    "check_frame_memory",
    "solve",
    "solve_async",
]
