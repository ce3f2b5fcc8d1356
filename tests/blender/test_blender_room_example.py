"""The lit-room example (examples/blender/room.py, room_reference.py, room_score.py) at a tiny
size: 3 frames, cells of 0.5 m, the add-on's Preview quality, 8 Cycles samples.

Each script runs in a fresh Python process with its own ``BLENDER_USER_RESOURCES`` (this
session's add-on registration must not meet the one room.py makes).  Checked: the scripts
succeed; the bake and the reference have the same (frames, vertices, 3) shape, matching the
mesh file; the scores are finite; an sthr bake scored against itself gives exactly 0; the
bake and Cycles agree on the room's brightness within what 8 samples and 0.5 m cells allow
(a wrong light unit — 4π on the spot, π on the area light — is far outside that); and the
scored vertices are what room_score.py's docstring says they are.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "blender"
FRAMES = 3


def _run(script: str, *args: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, f"{script}: " + proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


@pytest.fixture(scope="module")
def baked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("sthr")
    out = tmp_path_factory.mktemp("room")
    _run("room.py", "--out", str(out), "--frames", str(FRAMES), "--cell", "0.5", "--quality", "PREVIEW")
    _run("room_reference.py", "--blend", str(out / "room.blend"), "--out", str(out), "--samples", "8")
    return out


def _score(out: Path, bake: str, ref: str, name: str) -> dict:
    js = out / name
    text = _run(
        "room_score.py", "--mesh", str(out / "room_mesh.npz"), "--bake", str(out / bake),
        "--reference", str(out / ref), "--json", str(js),
    )
    assert "relative L1" in text and "flicker excess" in text
    return json.loads(js.read_text())


@pytest.mark.needs_sthr
@pytest.mark.slow
def test_room_scripts_run_and_agree_in_shape(baked: Path):
    with np.load(baked / "room_mesh.npz") as z:
        n_verts = int(z["counts"].sum())
        names = [str(n) for n in z["names"]]
    assert names == sorted(["floor", "ceiling", "front", "back", "left", "right", "box", "pillar", "panel"])
    ours, ref = np.load(baked / "sthr.npy"), np.load(baked / "reference.npy")
    assert ours.shape == ref.shape == (FRAMES, n_verts, 3)
    assert np.isfinite(ours).all() and np.isfinite(ref).all()
    info = json.loads((baked / "sthr.json").read_text())
    assert info["bake_s"] > 0 and info["vertices"] == n_verts
    ref_info = json.loads((baked / "reference.json").read_text())
    assert ref_info["samples"] == 8 and ref_info["frames"] == list(range(1, FRAMES + 1))


@pytest.mark.needs_sthr
@pytest.mark.slow
def test_room_score_is_finite_and_zero_against_itself(baked: Path):
    s = _score(baked, "sthr.npy", "reference.npy", "score.json")
    assert s["frames"] == FRAMES and 0 < s["vertices_scored"] < s["vertices_total"]
    for key in ("l1", "rms", "flicker_excess", "flicker_bake", "flicker_reference"):
        assert math.isfinite(s[key]), key
    assert s["l1"] > 0.0  # two different renderers never agree exactly
    # 8 samples and 0.5 m cells: about 0.13 L1 and a mean within a few per cent measured; a light
    # off by a unit factor (π, 4π) moves the mean by far more than this.
    assert 0.85 < s["mean_bake"] / s["mean_reference"] < 1.15, s
    assert s["l1"] < 0.35, s
    itself = _score(baked, "sthr.npy", "sthr.npy", "self.json")
    assert itself["l1"] == 0.0 and itself["rms"] == 0.0 and itself["flicker_excess"] == 0.0


@pytest.mark.needs_sthr
def test_scored_vertices_are_flat_interior_ones(baked: Path):
    sys.path.insert(0, str(EXAMPLES))
    try:
        import room_score
    finally:
        sys.path.remove(str(EXAMPLES))
    with np.load(baked / "room_mesh.npz") as z:
        mesh = {k: z[k] for k in z.files}
    keep = room_score.flat_interior(mesh, 0.05)
    obj = np.repeat(mesh["names"], mesh["counts"])
    pos = mesh["positions"]
    size = mesh["room_size"]
    assert not keep[obj == "panel"].any()
    on_planes = ((np.abs(pos) < 1e-6) | (np.abs(pos - size) < 1e-6)).sum(axis=1)
    room = np.isin(obj, ["floor", "ceiling", "front", "back", "left", "right"])
    assert (on_planes[room] >= 1).all()
    assert not keep[room & (on_planes >= 2)].any()  # no room edge or corner
    assert keep[room & (on_planes == 1)].sum() > 0.5 * (room & (on_planes == 1)).sum()
    below_lamp = (obj == "ceiling") & (np.abs(pos[:, 0] - 2.0) < 0.3) & (np.abs(pos[:, 1] - 1.5) < 0.3)
    assert below_lamp.any() and not keep[below_lamp].any()
