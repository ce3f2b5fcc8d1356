"""Smoke test of an extension zip in the running Blender (``bpy``), as a user would use it.

    python tests/blender/smoke_bake.py --zip dist/space_time_radiosity-0.1.0.zip --work DIR

In a fresh ``BLENDER_USER_RESOURCES`` under ``DIR``: install the zip (Blender's *Install from
Disk*, which also installs the bundled ``sthr`` wheel), check it registered, build a small
animated scene (``test_blender_bake.moving_box_scene``: a closed room lit by its emissive
ceiling, a box sliding across it over 5 frames), bake it, play it back (the colours at every frame are the solver's, and the box's
shadow moves), save and reopen the .blend and play it back again from the file alone, then
Clear Bake and check that the file is as it was before the bake.  Prints ``SMOKE OK`` and a
JSON line of timings; any failure raises (non-zero exit).  ``test_blender_smoke.py`` runs it in
a subprocess; ``scripts/test_blender_versions.sh`` runs that test in every Blender version.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--zip", required=True, help="the extension zip to install")
    ap.add_argument("--work", required=True, type=Path, help="scratch folder (user resources, .blend)")
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = str(args.work / "user")
    sys.path.insert(0, str(Path(__file__).resolve().parent))

    t0 = time.perf_counter()
    import importlib.util

    import bpy

    # A development venv may have sthr installed itself; a user's Blender has only the wheel's.
    shadowed = importlib.util.find_spec("sthr") is not None

    from installed import install_extension

    timings: dict[str, float] = {"import_bpy_s": time.perf_counter() - t0}
    t = time.perf_counter()
    install_extension(args.zip)
    timings["install_s"] = time.perf_counter() - t
    import numpy as np
    import sthr

    user = args.work / "user"
    installed = sorted((user / "extensions" / ".local").glob("**/site-packages/sthr/__init__.py"))
    assert installed, "installing the extension did not install its sthr wheel"
    from_extension = os.path.samefile(sthr.__file__, installed[0])  # symlinks, case (Windows, macOS)
    assert from_extension or shadowed, f"sthr is not the extension's wheel: {sthr.__file__}"
    assert hasattr(bpy.types.Scene, "sthr") and bpy.ops.sthr.bake.poll(), "the add-on did not register"

    # The scene helpers import the add-on by its source-tree name, which now is the installed one.
    from blender_helpers import clear_scene, read_radiance, snapshot
    from test_blender_bake import FRAMES, moving_box_scene

    from space_time_radiosity import operators

    bpy.ops.wm.read_homefile(app_template="")
    clear_scene()
    moving_box_scene()  # the bake tests' scene: a room lit by its ceiling, a box sliding across
    blend = str(args.work / "smoke.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    before = snapshot()

    t = time.perf_counter()
    assert bpy.ops.sthr.bake() == {"FINISHED"}, "bake did not finish"
    timings["bake_s"] = time.perf_counter() - t
    solution, index = operators.last_solution["solution"], operators.last_solution["indices"]
    played = {}
    for name in ("Room", "Box"):
        ob = bpy.data.objects[name]
        played[name] = np.stack([read_radiance(ob, f) for f in range(1, FRAMES + 1)])
        # Playback shows the solver's values at every frame (float32 storage: 1e-6 relative).
        np.testing.assert_allclose(played[name], solution.corner_radiance(index[name]), rtol=1e-5, atol=1e-6)
    floor = played["Room"]
    assert np.isfinite(floor).all() and floor.max() > 0.0
    change = np.abs(floor[-1] - floor[0]) / np.maximum(floor[0], 1e-6)
    assert change.max() > 0.1, f"the box's shadow does not move: largest change {change.max():.3f}"

    # The animation lives in the file: reopen it and play it back without the solver's result.
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.wm.open_mainfile(filepath=blend)
    for f in range(1, FRAMES + 1):
        np.testing.assert_array_equal(read_radiance(bpy.data.objects["Room"], f), floor[f - 1])

    t = time.perf_counter()
    assert bpy.ops.sthr.clear_bake() == {"FINISHED"}, "Clear Bake did not finish"
    timings["clear_s"] = time.perf_counter() - t
    bpy.context.scene.frame_set(1)
    after = snapshot()
    diff = {k: (before.get(k), after.get(k)) for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    assert not diff, f"Clear Bake left the file changed: {diff}"
    assert not bpy.ops.sthr.clear_bake.poll(), "Clear Bake still sees a bake"

    print("SMOKE OK")
    info = {
        "blender": bpy.app.version_string,
        "sthr": "extension wheel" if from_extension else f"environment ({sthr.__file__}), extension wheel installed",
        "frames": FRAMES,
        **{k: round(v, 3) for k, v in timings.items()},
    }
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
