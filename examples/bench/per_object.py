"""Per-object ratio of time-and-area mean radiance: runs against a reference (docs/benchmarks.md).

  .venv/bin/python examples/bench/per_object.py out/cycles_cornell/sthr/points.csv \
      out/cycles_cornell/reference.npy out/cycles_cornell/sthr_m2/samples_m2_o2_0.02.npy

POINTS is the points.csv of the `sthr bench` call (object and area weight of every grid point);
REFERENCE and every RUN are float32 .npy of shape (frames, points, 3) in that order: the reference
of `cycles_peer.py`, the `samples_*.npy` that `sthr bench --save-samples` writes, or cycles_peer's
`samples_cycles_<spp>.npy`. Prints, per run and per object, Σ_f Σ_p w·B / Σ_f Σ_p w·B_ref on the
channel mean (points of weight 0, i.e. on emitting faces, are left out), and the same over all
objects.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("points", type=Path)
    ap.add_argument("reference", type=Path)
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args()
    with open(args.points, newline="") as fh:
        pts = list(csv.DictReader(fh))
    obj = np.array([p["object_name"] for p in pts])
    w = np.array([float(p["weight"]) for p in pts])
    names = [n for n in dict.fromkeys(obj) if (w[obj == n] > 0).any()]
    ref = np.load(args.reference).mean(-1)
    if ref.shape[1] != len(pts):
        raise SystemExit(f"{args.reference}: {ref.shape[1]} points, points.csv has {len(pts)}")
    print("| run | " + " | ".join(names) + " | all |")
    print("|---" * (len(names) + 2) + "|")
    for run in args.runs:
        x = np.load(run).mean(-1)
        if x.shape != ref.shape:
            raise SystemExit(f"{run}: shape {x.shape}, reference {ref.shape}")
        cells = []
        for sel in [(obj == n) & (w > 0) for n in names] + [w > 0]:
            cells.append(f"{(x[:, sel] * w[sel]).sum() / (ref[:, sel] * w[sel]).sum():.3f}")
        print(f"| {run.name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
