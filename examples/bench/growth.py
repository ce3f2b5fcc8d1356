"""Cost growth of space-time radiosity (docs/benchmarks.md, "Cost growth").

Solves SPOTS (M2, default quality, clustering on at every size) at three polygon counts (walls cut into
n × n quads: 408, 888 and 1 758 faces, about ×2 each) and at three animation lengths with the
same motion (150, 300, 600 frames of one full turn of the spotlights, ×2 each), one after the
other, and prints a Markdown table of wall time, peak memory, elements and links with the ratio
to the previous row.

  .venv/bin/python examples/bench/growth.py [--sthr target/release/sthr] [--frames 150]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import tempfile


def solve(sthr: str, args: list[str]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as out:
        text = subprocess.run(
            [sthr, "solve", "--quiet", "--clustering-min-faces", "0", "--out", out, *args],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    t = float(re.search(r"time\s+([\d.]+) s", text).group(1))
    mem = float(re.search(r"memory\s+([\d.]+) MB", text).group(1))
    elems = int(re.search(r"hierarchy\s+(\d+) elements", text).group(1))
    links = int(re.search(r"(\d+) links \+ (\d+) light links", text).group(1))
    return {"time": t, "mem": mem, "elements": elems, "links": links}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sthr", default="target/release/sthr")
    ap.add_argument("--frames", type=int, default=150, help="frames of the polygon sweep")
    ap.add_argument("--detail", type=int, default=8, help="quads per wall side of the length sweep")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    rows = []
    for n in (8, 12, 17):
        rows.append((f"{6 * n * n + 24} faces, {a.frames} frames",
                     solve(a.sthr, ["--scene", "spots", "--detail", str(n), "--frames", str(a.frames)])))
    for frames in (150, 300, 600):
        rows.append((f"{6 * a.detail**2 + 24} faces, {frames} frames",
                     solve(a.sthr, ["--scene", "spots", "--detail", str(a.detail), "--frames", str(frames)])))
    print(f"load average {os.getloadavg()[0]:.2f}")
    print("| run | time (s) | × prev | peak memory (MB) | × prev | elements | links |")
    print("|---|---|---|---|---|---|---|")
    for i, (label, r) in enumerate(rows):
        prev = rows[i - 1][1] if i % 3 else None
        tr = f"{r['time'] / prev['time']:.2f}" if prev else "–"
        mr = f"{r['mem'] / prev['mem']:.2f}" if prev else "–"
        print(f"| {label} | {r['time']:.2f} | {tr} | {r['mem']:.0f} | {mr} | {r['elements']} | {r['links']} |")


if __name__ == "__main__":
    main()
