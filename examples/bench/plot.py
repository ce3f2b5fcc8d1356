"""Plots and equal-error tables from `sthr bench` / `cycles_peer.py` CSV files (docs/benchmarks.md).

  .venv/bin/python examples/bench/plot.py out/bench_spots/runs.csv \
      --series out/bench_spots/series.csv --out docs/img/spots
  .venv/bin/python examples/bench/plot.py out/cycles_cornell/runs.csv out/cycles_cornell/sthr/runs.csv \
      --series out/cycles_cornell/series.csv out/cycles_cornell/sthr/series.csv \
      --baseline cycles_ --out docs/img/cycles_cornell

Writes OUT_error.png (error against time per method, log-log, with each run's flicker in a second
panel) and OUT_series.png (radiance against time at the probe point per method), and prints the
speed-up of every other method over the baseline at equal error (log-log interpolation on each
method's Pareto front, no extrapolation).
"""

from __future__ import annotations

import argparse
import csv
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402

STYLE = {"haar": ("tab:red", "s"), "m2": ("tab:blue", "o"), "m3": ("tab:green", "^"), "fbf": ("black", "x")}


def read(paths):
    rows = []
    for p in paths:
        with open(p, newline="") as fh:
            rows.extend(csv.DictReader(fh))
    return rows


def group(rows):
    """Runs that form curves, by curve label (cycles_<spp> runs form one 'cycles' curve)."""
    out = defaultdict(list)
    for r in rows:
        m = r["method"]
        if m.startswith("reference") or m.startswith("cycles_ref"):
            continue
        out["cycles" if m.startswith("cycles_") else m].append(r)
    return out


def num(r, key):
    try:
        v = float(r[key])
    except (KeyError, ValueError):
        return math.nan
    return v


def front(runs, metric):
    pts = sorted((num(r, "time_s"), num(r, metric)) for r in runs)
    out = []
    for t, e in pts:
        if t > 0 and e > 0 and math.isfinite(e) and (not out or e < out[-1][1]):
            out.append((t, e))
    return out


def time_at(fr, e):
    for (t0, e0), (t1, e1) in zip(fr, fr[1:]):
        if e1 <= e <= e0:
            s = (math.log(e) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + s * (math.log(t1) - math.log(t0)))
    return None


def speedups(curves, baseline, metric):
    base = [k for k in curves if k.startswith(baseline.rstrip("_"))]
    if not base:
        return []
    b = base[0]
    lines = [f"speed-up over {b} at equal {metric}:",
             "| error | " + b + " time (s) | " + " | ".join(f"{k} time (s) | speed-up" for k in curves if k != b) + " |",
             "|---" * (2 + 2 * (len(curves) - 1)) + "|"]
    fronts = {k: front(v, metric) for k, v in curves.items()}
    for t_b, e in fronts[b]:
        cells = [f"{e:.4f}", f"{t_b:.2f}"]
        for k in curves:
            if k == b:
                continue
            t = time_at(fronts[k], e)
            if t:
                cells += [f"{t:.2f}", f"{t_b / t:.1f}×"]
            elif fronts[k] and fronts[k][0][1] <= e:
                # Even this method's fastest run is more accurate: the speed-up is at least this.
                cells += [f"{fronts[k][0][0]:.2f}", f"≥{t_b / fronts[k][0][0]:.1f}×"]
            else:
                cells += ["–", "–"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("csv", nargs="+")
    ap.add_argument("--series", nargs="*", default=[])
    ap.add_argument("--metric", default="grid_l2_mean")
    ap.add_argument("--baseline", default="fbf", help="curve the speed-ups are measured against")
    ap.add_argument("--title", default="")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = read(args.csv)
    curves = group(rows)

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(9, 3.6), dpi=90)
    for k, runs in curves.items():
        # "<method>+fg" (a final-gather run renamed): the method's colour, dashed, open markers.
        base, fg = k.split("+")[0], "+fg" in k
        color, marker = STYLE.get(base, ("tab:purple", "D"))
        pts = sorted(((num(r, "time_s"), num(r, args.metric), num(r, "flicker_mean")) for r in runs))
        ts, es, fs = zip(*pts)
        face = "white" if fg else color
        ax.loglog(ts, es, marker=marker, color=color, label=k, ls="--" if fg else "-", mfc=face)
        ax2.loglog(es, fs, marker=marker, color=color, linestyle="none", label=k, mfc=face)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel(args.metric.replace("_", " "))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax2.set_xlabel(args.metric.replace("_", " "))
    ax2.set_ylabel("flicker (mean Φ)")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    if args.title:
        fig.suptitle(args.title, fontsize=10)
    fig.tight_layout()
    fig.savefig(f"{out}_error.png")
    print(f"wrote {out}_error.png")

    if args.series:
        srows = read(args.series)
        fig, ax = plt.subplots(figsize=(9, 3.4), dpi=90)
        by = defaultdict(list)
        for r in srows:
            by[(r["method"], r["threshold"])].append(r)
        # Per method: the finest run (smallest threshold; for Cycles the largest spp), plus references.
        chosen = {}
        for (m, th), rs in by.items():
            if m == "reference_samples":
                continue
            key = "cycles" if m.startswith("cycles_") and not m.startswith("cycles_ref") else m
            th_f = float(th)
            score = -th_f if key == "cycles" else th_f
            if key not in chosen or score < chosen[key][0]:
                chosen[key] = (score, m, th, rs)
        for key, (_, m, th, rs) in sorted(chosen.items()):
            rs = sorted(rs, key=lambda r: int(r["frame"]))
            t = [float(r["time_s"]) for r in rs]
            y = [(float(r["r"]) + float(r["g"]) + float(r["b"])) / 3 for r in rs]
            color, _ = STYLE.get(key.split("+")[0], ("tab:purple", "D"))
            if key.startswith("reference") or key.startswith("cycles_ref"):
                color = "grey"
            lab = f"{m} ε={th}" if not m.startswith("cycles") else f"{m}"
            ax.plot(t, y, color=color, lw=1.6 if color == "grey" else 1.0, label=lab,
                    ls="--" if color == "grey" else "-")
        p = srows[0]
        ax.set_title(f"{p['scene']}: radiance (channel mean) at probe point {p['point']}", fontsize=9)
        ax.set_xlabel("animation time (s)")
        ax.set_ylabel("radiance (W sr⁻¹ m⁻²)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
        fig.tight_layout()
        fig.savefig(f"{out}_series.png")
        print(f"wrote {out}_series.png")

    for line in speedups(curves, args.baseline, args.metric):
        print(line)


if __name__ == "__main__":
    main()
