"""Scene construction, array conversion and the JSON round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

import scenes
import sthr


def test_counts_and_names(box_scene):
    assert box_scene.object_count == 1
    assert box_scene.light_count == 0
    assert box_scene.frame_count == 3
    assert box_scene.frame_start == 1
    assert box_scene.fps == 24.0
    assert box_scene.face_count == 6
    assert box_scene.object_names == ["Box"]


def test_add_returns_indices(box_arrays, identity):
    v, fs, fi = box_arrays
    scene = sthr.Scene(frame_start=10, frame_count=2, fps=30.0)
    assert scene.add_object("A", v, fs, fi, np.full((6, 3), 0.5), np.zeros((6, 3)), identity) == 0
    assert scene.add_object("B", v, fs, fi, np.full((6, 3), 0.5), np.zeros((6, 3)), identity) == 1
    assert scene.add_point_light("P", (0.5, 0.5, 0.9), (1, 1, 1), 10.0) == 0
    assert scene.add_spot_light("S", [0.5, 0.5, 0.9], [0, 0, -1], [1, 1, 1], 5.0, 0.7, 0.1) == 1
    assert scene.add_sun_light("Sun", (0, 0, -1), (1, 1, 1), 3.0) == 2
    assert scene.light_names == ["P", "S", "Sun"]
    assert scene.object_count == 2 and scene.light_count == 3


def test_json_round_trip(box_arrays, identity):
    v, fs, fi = box_arrays
    scene = sthr.Scene(frame_start=5, frame_count=4, fps=25.0)
    mats = np.repeat(identity[None], 4, axis=0)
    mats[:, 0, 3] = [0.0, 0.1, 0.2, 0.3]
    rho = np.linspace(0.1, 0.9, 18).reshape(6, 3)
    scene.add_object("Moving", v, fs, fi, rho, np.zeros((6, 3)), mats,
                     emission_scale=[1.0, 0.5, 0.25, 0.0], two_sided=True)
    scene.add_point_light("P", np.array([[0.5, 0.5, 0.9]] * 4), (1, 0.5, 0.25), [1.0, 2.0, 3.0, 4.0])
    scene.add_spot_light("S", (0.5, 0.5, 0.9), (0, 0, -1), (1, 1, 1), 5.0, cone_angle=0.7, blend=0.1)
    scene.add_sun_light("Sun", (0.1, 0.2, -1.0), (1, 1, 1), 3.0)

    text = scene.to_json()
    data = json.loads(text)
    assert data["frames"] == {"start": 5, "count": 4, "fps": 25.0}
    obj = data["objects"][0]
    assert obj["name"] == "Moving"
    assert obj["two_sided"] is True
    assert obj["emission_scale"] == [1.0, 0.5, 0.25, 0.0]
    assert np.allclose(np.array(obj["world_from_object"]), mats)
    assert np.allclose(np.array(obj["reflectance"]), rho)
    assert obj["mesh"]["face_indices"] == fi.tolist()
    assert [light["kind"]["type"] for light in data["lights"]] == ["point", "spot", "sun"]

    back = sthr.Scene.from_json(text)
    assert back == scene
    assert back.to_json() == text
    assert back.frame_start == 5 and back.frame_count == 4 and back.fps == 25.0
    assert back.object_count == 1 and back.light_count == 3


def test_write_and_read(tmp_path, box_scene):
    path = tmp_path / "scene.json"
    box_scene.write(path)
    assert sthr.Scene.read(path) == box_scene
    assert sthr.Scene.read(str(path)) == box_scene


def test_array_likes_are_accepted(box_arrays, identity):
    v, fs, fi = box_arrays
    ref = sthr.Scene(frame_count=2)
    ref.add_object("O", v, fs, fi, np.full((6, 3), 0.5), np.ones((6, 3)), identity)

    # lists, other dtypes, a non-contiguous view, a broadcast (3,) colour, a (1, 4, 4) stack
    other = sthr.Scene(frame_count=2)
    v_fortran = np.asfortranarray(v)
    v_view = np.concatenate([v, np.zeros_like(v)], axis=1)[:, :3]
    assert not v_view.flags.c_contiguous
    other.add_object("O", v_view.astype(np.float32), fs.astype(np.int64).tolist(),
                     fi.astype(np.int32), [0.5, 0.5, 0.5], np.ones((6, 3), np.float32),
                     identity[None].tolist())
    assert other.to_json() == ref.to_json()
    third = sthr.Scene(frame_count=2)
    third.add_object("O", v_fortran, tuple(fs), fi.astype(np.uint64), np.full((6, 3), 0.5),
                     (1.0, 1.0, 1.0), identity)
    assert third == ref


def test_emission_scale_forms(box_arrays, identity):
    v, fs, fi = box_arrays
    scene = sthr.Scene(frame_count=3)
    scene.add_object("A", v, fs, fi, [0.5] * 3, [1.0] * 3, identity, emission_scale=None)
    scene.add_object("B", v, fs, fi, [0.5] * 3, [1.0] * 3, identity, emission_scale=2.0)
    scene.add_object("C", v, fs, fi, [0.5] * 3, [1.0] * 3, identity, emission_scale=[1, 2, 3])
    objs = json.loads(scene.to_json())["objects"]
    assert [o["emission_scale"] for o in objs] == [[], [2.0], [1.0, 2.0, 3.0]]


def test_validate_reports_skipped_faces(box_arrays, identity):
    v, fs, fi = box_arrays
    v = np.vstack([v, [[2.0, 2.0, 2.0]]])
    fs = np.append(fs, 3)
    fi = np.append(fi, [8, 8, 8])  # a degenerate triangle, face 6
    scene = sthr.Scene(frame_count=1)
    scene.add_object("Box", v, fs, fi, np.full((7, 3), 0.5), np.zeros((7, 3)), identity)
    report = scene.validate()
    assert report["skipped_faces"] == [(0, 6)]
    assert report["degenerate_faces"] == [(0, 6)] and report["duplicate_faces"] == []
    assert any("'Box'" in w and "zero area" in w for w in report["warnings"])
    assert any("nothing in the scene emits light" in w for w in report["warnings"])


def test_validate_reports_duplicate_faces(box_arrays, identity):
    """Issue 20: a face given twice doubled its reflected light without a word."""
    v, fs, fi = box_arrays
    fs2 = np.append(fs, fs[:1])
    fi2 = np.append(fi, fi[:4])  # face 0 again, face 6
    scene = sthr.Scene(frame_count=1)
    scene.add_object("Box", v, fs2, fi2, np.full((7, 3), 0.5), np.ones((7, 3)), identity)
    report = scene.validate()
    assert report["duplicate_faces"] == [(0, 6, 0, 0)]
    assert report["skipped_faces"] == [(0, 6)]
    assert any("'Box'" in w and "coincide" in w for w in report["warnings"])
    solution = sthr.solve(scene, sthr.Settings.preview())
    r = solution.corner_radiance(0)
    assert np.array_equal(r[:, 24:28], r[:, 0:4])


def test_scene_snapshot_is_independent(box_arrays, identity):
    """Adding to a scene after a copy was taken by from_json must not change the copy."""
    scene = scenes.closed_box_scene(frames=2)
    copy = sthr.Scene.from_json(scene.to_json())
    v, fs, fi = box_arrays
    scene.add_object("Second", v, fs, fi, [0.5] * 3, [0.0] * 3, identity)
    assert copy.object_count == 1 and scene.object_count == 2
    assert copy != scene


def test_repr(box_scene):
    assert "frame_count=3" in repr(box_scene)
    assert "objects=1" in repr(box_scene)


def test_environment_light(identity):
    """A one-sided plane (ρ = 0.5) under a sky of radiance colour × intensity bakes to ρ·L at
    every corner and frame (an open hemisphere: every shadow ray escapes, no sampling error)."""
    scene = sthr.Scene(frame_start=1, frame_count=2, fps=24.0)
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
    scene.add_object("Plane", v, np.array([4], np.uint32), np.array([0, 1, 2, 3], np.uint32),
                     np.full((1, 3), 0.5), np.zeros((1, 3)), identity)
    assert scene.add_environment_light("World", (0.8, 0.6, 0.4), [1.0, 1.0]) == 0
    assert json.loads(scene.to_json())["lights"][0]["kind"] == {"type": "environment"}
    rgb = sthr.solve(scene, sthr.Settings()).corner_radiance(0)
    np.testing.assert_allclose(rgb, np.broadcast_to(0.5 * np.array([0.8, 0.6, 0.4]), rgb.shape), rtol=1e-6)
    with pytest.raises(sthr.InvalidSceneError):
        bad = sthr.Scene(frame_start=1, frame_count=2, fps=24.0)
        bad.add_object("Plane", v, np.array([4], np.uint32), np.array([0, 1, 2, 3], np.uint32),
                       np.full((1, 3), 0.5), np.zeros((1, 3)), identity)
        bad.add_environment_light("World", (1, 1, 1), [1.0, 2.0, 3.0])  # 3 values for 2 frames


def test_shown_reflectance_and_occludes_reach_the_scene(box_arrays, identity):
    """The reflectance the output shows and an object that blocks no light go into the scene
    (written only when set), and a wrong shape or a shown channel where ρ is 0 names the object."""
    v, fs, fi = box_arrays
    scene = sthr.Scene(frame_count=1)
    shown = np.full((6, 3), 0.4)
    scene.add_object("Wall", v, fs, fi, np.full((6, 3), 0.5), np.zeros((6, 3)), identity, shown_reflectance=shown)
    scene.add_object("Lamp", v, fs, fi, np.zeros((6, 3)), np.ones((6, 3)), identity, occludes=False)
    wall, lamp = json.loads(scene.to_json())["objects"]
    assert np.allclose(wall["shown_reflectance"], shown) and "occludes" not in wall
    assert lamp["occludes"] is False and "shown_reflectance" not in lamp
    with pytest.raises(sthr.InvalidSceneError, match="Bad"):
        scene.add_object("Bad", v, fs, fi, np.full((6, 3), 0.5), np.zeros((6, 3)), identity, shown_reflectance=np.ones((5, 3)) * 0.4)
    with pytest.raises(sthr.InvalidSceneError, match="Dark.*shown reflectance"):
        scene.add_object("Dark", v, fs, fi, np.zeros((6, 3)), np.zeros((6, 3)), identity, shown_reflectance=shown)
