#!/usr/bin/env python3
"""The Cycles parity suite, long version: every row of ``tests/blender/parity.py`` at higher samples.

For each row (one small scene per feature) Cycles bakes EMIT + DIFFUSE to vertex colours twice
(two seeds) and the add-on bakes at ``--quality``; prints, per row, frame and object, both
per-object means, their ratio, the per-vertex relative L1 (and Cycles' own, from its two seeds),
Cycles' σ of one bake's mean and the tolerance ``4σ/mean + ε`` (ε of the preset), as a Markdown
table.

Usage::

    .venv/bin/python examples/blender/parity.py [--spp 256] [--quality DEFAULT]
        [--rows add_shader,area_room,principled,image,world,curve_text,instance,keyframed]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="sthr-parity-"))
    import bpy  # noqa: PLC0415  (after BLENDER_USER_RESOURCES)

    sys.path.insert(0, str(ROOT / "addon"))
    sys.path.insert(0, str(ROOT / "tests" / "blender"))
    import space_time_radiosity  # noqa: PLC0415

    from blender_helpers import clear_scene  # noqa: PLC0415
    import parity  # noqa: PLC0415

    ap = argparse.ArgumentParser(description="Compare the add-on's bake with Cycles', feature by feature")
    ap.add_argument("--spp", type=int, default=256, help="Cycles samples per bake (default 256)")
    ap.add_argument("--quality", default="DEFAULT", choices=sorted(parity.QUALITY_PRESETS))
    ap.add_argument("--rows", default=",".join(parity.ROWS), help="comma-separated rows (default all)")
    args = ap.parse_args(argv)
    rows = [r for r in args.rows.split(",") if r]
    unknown = [r for r in rows if r not in parity.ROWS]
    if unknown:
        ap.error(f"unknown rows {unknown}; known: {', '.join(parity.ROWS)}")

    space_time_radiosity.register()
    try:
        results = []
        for name in rows:
            bpy.ops.wm.read_homefile(app_template="")
            clear_scene()
            t0 = time.perf_counter()
            results += parity.compare(name, args.spp, args.quality)
            print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        print(f"Cycles {args.spp} spp (two seeds), add-on {args.quality} (ε = {parity.QUALITY_PRESETS[args.quality]})")
        print(parity.table(results))
    finally:
        # bpy 4.2 crashes and 4.5 hangs when Python exits with the add-on still registered.
        space_time_radiosity.unregister()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
