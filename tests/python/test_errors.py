"""Every error class for its bad input, with messages naming the object and argument."""

from __future__ import annotations

import numpy as np
import pytest

import scenes
import sthr


def add_box(scene, name="Box", **overrides):
    v, fs, fi = scenes.closed_box_arrays()
    args = dict(
        vertices=v,
        face_sizes=fs,
        face_indices=fi,
        reflectance=np.full((6, 3), 0.5),
        emission=np.full((6, 3), 1.0),
        world_from_object=np.eye(4),
    )
    args.update(overrides)
    return scene.add_object(name, **args)


def test_hierarchy():
    assert issubclass(sthr.Error, Exception)
    for cls, builtin in [
        (sthr.InvalidSceneError, ValueError),
        (sthr.InvalidSettingsError, ValueError),
        (sthr.MemoryBudgetError, MemoryError),
        (sthr.SceneIOError, OSError),
    ]:
        assert issubclass(cls, sthr.Error) and issubclass(cls, builtin)
    assert issubclass(sthr.CancelledError, sthr.Error)
    assert not issubclass(sthr.CancelledError, ValueError)
    assert sthr.InvalidSceneError.__module__ == "sthr"
    assert sthr.InvalidSceneError.__doc__


def test_nan_transform_names_object_and_frame():
    scene = sthr.Scene(frame_start=1, frame_count=3)
    mats = np.repeat(np.eye(4)[None], 3, axis=0)
    mats[1, 0, 3] = np.nan
    with pytest.raises(sthr.InvalidSceneError, match="Lamp shade") as info:
        add_box(scene, "Lamp shade", world_from_object=mats)
    assert "world_from_object" in str(info.value)
    assert "frame 2" in str(info.value)
    assert info.value.kind == "NonFinite"
    assert scene.object_count == 0  # a failed add leaves the scene unchanged


def test_nan_vertex():
    v, _, _ = scenes.closed_box_arrays()
    v[3, 1] = np.inf
    with pytest.raises(sthr.InvalidSceneError, match="'Box'.*non-finite"):
        add_box(sthr.Scene(), vertices=v)


def test_zero_area_only_mesh_is_empty_scene():
    scene = sthr.Scene(frame_count=2)
    v = np.zeros((4, 3))
    scene.add_object("Flat", v, [4], [0, 1, 2, 3], [[0.5] * 3], [[0.0] * 3], np.eye(4))
    with pytest.raises(sthr.InvalidSceneError) as info:
        scene.validate()
    assert info.value.kind == "EmptyScene"
    with pytest.raises(sthr.InvalidSceneError):
        sthr.solve(scene)


def test_empty_scene():
    with pytest.raises(sthr.InvalidSceneError, match="no object"):
        sthr.Scene(frame_count=4).validate()


def test_reflectance_one_names_object_and_face():
    rho = np.full((6, 3), 0.5)
    rho[4] = [0.2, 1.0, 0.2]
    with pytest.raises(sthr.InvalidSceneError, match=r"object 'Wall', face 4") as info:
        add_box(sthr.Scene(), "Wall", reflectance=rho)
    assert info.value.kind == "InvalidMaterial"
    assert info.value.object == "Wall" and info.value.face == 4


def test_negative_emission():
    le = np.ones((6, 3))
    le[0, 2] = -1.0
    with pytest.raises(sthr.InvalidSceneError, match="face 0"):
        add_box(sthr.Scene(), emission=le)


def test_mismatched_frame_count_transform():
    mats = np.repeat(np.eye(4)[None], 3, axis=0)
    with pytest.raises(sthr.InvalidSceneError, match=r"world_from_object.*3 entries.*5") as info:
        add_box(sthr.Scene(frame_count=5), "Mover", world_from_object=mats)
    assert info.value.kind == "FrameCountMismatch"
    assert "Mover" in str(info.value)


def test_mismatched_frame_count_emission_scale():
    with pytest.raises(sthr.InvalidSceneError, match="emission_scale"):
        add_box(sthr.Scene(frame_count=5), emission_scale=[1.0, 2.0])


def test_mismatched_frame_count_light():
    scene = sthr.Scene(frame_count=4)
    with pytest.raises(sthr.InvalidSceneError, match=r"intensity of light 'Key'.*2 entries"):
        scene.add_point_light("Key", (0, 0, 1), (1, 1, 1), [1.0, 2.0])
    assert scene.light_count == 0


def test_wrong_shapes_name_the_argument():
    v, fs, fi = scenes.closed_box_arrays()
    with pytest.raises(sthr.InvalidSceneError, match=r"object 'Box'.*'vertices'.*\(8, 2\)"):
        add_box(sthr.Scene(), vertices=v[:, :2])
    with pytest.raises(sthr.InvalidSceneError, match=r"'reflectance'.*\(6, 3\)"):
        add_box(sthr.Scene(), reflectance=np.full((5, 3), 0.5))
    with pytest.raises(sthr.InvalidSceneError, match="'world_from_object'"):
        add_box(sthr.Scene(), world_from_object=np.eye(3))
    with pytest.raises(sthr.InvalidSceneError, match="'face_sizes'"):
        add_box(sthr.Scene(), face_sizes=fs.reshape(2, 3))
    with pytest.raises(sthr.InvalidSceneError, match=r"light 'L'.*'position'"):
        sthr.Scene().add_point_light("L", (0, 0), (1, 1, 1), 1.0)
    # wrong shapes are ValueErrors too
    with pytest.raises(ValueError):
        add_box(sthr.Scene(), emission=np.ones((6, 4)))


def test_corner_count_mismatch():
    _, fs, fi = scenes.closed_box_arrays()
    with pytest.raises(sthr.InvalidSceneError, match="corners") as info:
        add_box(sthr.Scene(), face_indices=fi[:-1])
    assert info.value.kind == "MismatchedArrays"


def test_non_numeric_is_type_error():
    with pytest.raises(TypeError, match=r"object 'Box'.*'vertices'"):
        add_box(sthr.Scene(), vertices="not an array")
    with pytest.raises(TypeError, match="'face_indices'.*integers"):
        _, _, fi = scenes.closed_box_arrays()
        add_box(sthr.Scene(), face_indices=fi.astype(float))


def test_bad_indices():
    _, _, fi = scenes.closed_box_arrays()
    bad = fi.astype(np.int64)
    bad[5] = -1
    with pytest.raises(sthr.InvalidSceneError, match=r"'face_indices'\[5\] = -1"):
        add_box(sthr.Scene(), face_indices=bad)
    bad[5] = 8
    with pytest.raises(sthr.InvalidSceneError, match=r"face 1: vertex index 8 out of range"):
        add_box(sthr.Scene(), face_indices=bad)


def test_ngon_is_invalid_face():
    v = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 6)[:-1]])
    with pytest.raises(sthr.InvalidSceneError, match="face 0.*5 corners") as info:
        sthr.Scene().add_object("Penta", v, [5], range(5), [[0.5] * 3], [[0.0] * 3], np.eye(4))
    assert info.value.kind == "InvalidFace"


def test_singular_and_shearing_transforms():
    with pytest.raises(sthr.InvalidSceneError) as info:
        add_box(sthr.Scene(), "Squashed", world_from_object=np.diag([1.0, 0.0, 1.0, 1.0]))
    assert info.value.kind == "InvalidTransform" and "Squashed" in str(info.value)
    shear = np.eye(4)
    shear[0, 1] = 0.5
    with pytest.raises(sthr.InvalidSceneError) as info:
        add_box(sthr.Scene(), "Sheared", world_from_object=shear)
    assert info.value.kind == "InvalidTransform"


def test_bad_frame_range():
    with pytest.raises(sthr.InvalidSceneError, match="frame"):
        sthr.Scene(frame_count=0)
    with pytest.raises(sthr.InvalidSceneError, match="frame"):
        sthr.Scene(frame_count=-3)
    with pytest.raises(sthr.InvalidSceneError, match="per second"):
        sthr.Scene(frame_count=2, fps=0.0)


def test_bad_lights():
    scene = sthr.Scene(frame_count=2)
    with pytest.raises(sthr.InvalidSceneError, match=r"light 'Spot'.*cone"):
        scene.add_spot_light("Spot", (0, 0, 1), (0, 0, -1), (1, 1, 1), 1.0, cone_angle=0.0, blend=0.0)
    with pytest.raises(sthr.InvalidSceneError, match=r"light 'Spot'.*blend"):
        scene.add_spot_light("Spot", (0, 0, 1), (0, 0, -1), (1, 1, 1), 1.0, cone_angle=1.0, blend=2.0)
    with pytest.raises(sthr.InvalidSceneError, match=r"light 'Sun'.*direction"):
        scene.add_sun_light("Sun", (0, 0, 0), (1, 1, 1), 1.0)
    with pytest.raises(sthr.InvalidSceneError, match=r"light 'P'.*intensity"):
        scene.add_point_light("P", (0, 0, 1), (1, 1, 1), -1.0)
    with pytest.raises(sthr.InvalidSceneError, match=r"light 'P'"):
        scene.add_point_light("P", (0, np.nan, 1), (1, 1, 1), 1.0)
    assert scene.light_count == 0


def test_parse_error():
    with pytest.raises(sthr.InvalidSceneError) as info:
        sthr.Scene.from_json("{not json")
    assert info.value.kind == "Parse"
    with pytest.raises(sthr.InvalidSceneError, match="version"):
        sthr.Scene.from_json('{"version": 999, "frames": {"start": 1, "count": 1, "fps": 24.0}}')


def test_missing_file_is_scene_io_error(tmp_path):
    path = tmp_path / "missing.json"
    with pytest.raises(sthr.SceneIOError) as info:
        sthr.Scene.read(path)
    assert isinstance(info.value, OSError)
    assert str(path) in str(info.value)
    with pytest.raises(sthr.SceneIOError):
        sthr.Scene().write(tmp_path / "no" / "such" / "dir.json")


@pytest.mark.parametrize(
    "kwargs, setting",
    [
        ({"order": 0}, "order"),
        ({"order": 4}, "order"),
        ({"threshold": -1.0}, "threshold"),
        ({"threshold": float("nan")}, "threshold"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"space_points": 0}, "space_points"),
        ({"smoothing_angle": 4.0}, "smoothing_angle"),
        ({"memory_budget_mb": 0.0}, "memory_budget_mb"),
        ({"method": "fastest"}, "method"),
        ({"threads": -1}, "threads"),
        ({"gather_tolerance": -0.1}, "gather_tolerance"),
        ({"gather_tolerance": float("inf")}, "gather_tolerance"),
    ],
)
def test_bad_settings(kwargs, setting):
    with pytest.raises(sthr.InvalidSettingsError, match=setting) as info:
        sthr.Settings(**kwargs)
    assert isinstance(info.value, ValueError)
    assert info.value.setting == setting


def test_bad_setting_attribute_keeps_old_value():
    s = sthr.Settings(order=3)
    with pytest.raises(sthr.InvalidSettingsError, match="order"):
        s.order = 7
    assert s.order == 3
    with pytest.raises(TypeError):
        s.threshold = "fine"
    with pytest.raises(TypeError, match="unexpected keyword"):
        sthr.Settings(treshold=0.1)


def test_panic_becomes_sthr_error():
    job = sthr._sthr._panicking_job("boom in the solver")
    with pytest.raises(sthr.Error, match="panic.*boom in the solver") as info:
        job.result(timeout=10)
    assert type(info.value) is sthr.Error
    assert info.value.kind == "Panic"
    assert job.done


# ------------------------------------------------------------------------------------------------
# Issue 20
# ------------------------------------------------------------------------------------------------


def test_io_error_message_has_its_cause(tmp_path):
    """A folder that is a file gave "[Errno None] None: <path>"; the message now says why."""
    blocker = tmp_path / "bake"
    blocker.write_text("not a folder")
    scene = sthr.Scene(frame_count=1)
    add_box(scene)
    solution = sthr.solve(scene, sthr.Settings.preview())
    uvs = np.tile(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float), (6, 1))
    with pytest.raises(sthr.SceneIOError) as info:
        solution.write_lightmaps(0, uvs, blocker / "sub", resolution=8)
    text = str(info.value)
    assert "None" not in text and str(blocker) in text, text
    assert info.value.errno is not None and info.value.strerror, (info.value.errno, info.value.strerror)
    assert info.value.strerror in text


def test_huge_frame_counts_are_refused_up_front():
    """2^40 frames aborted the process (exit 134) when the output was allocated."""
    scene = sthr.Scene(frame_count=2**40)
    add_box(scene)
    with pytest.raises(sthr.MemoryBudgetError, match="frames need at least") as info:
        sthr.solve(scene)
    assert info.value.kind == "FrameMemory"
    with pytest.raises(sthr.MemoryBudgetError, match="memory budget of 1000"):
        sthr.check_frame_memory(10**8, 10_000, "the export", memory_budget_mb=1000.0)
    sthr.check_frame_memory(250, 10_000, "the export")


def test_emission_too_large_is_refused():
    """An emission of 1e308 solved to +inf everywhere and exited 0."""
    with pytest.raises(sthr.InvalidSceneError, match="'Box'.*too large"):
        add_box(sthr.Scene(), emission=np.full((6, 3), 1e308))


def test_mirror_changing_during_the_animation_names_object_and_frame():
    mats = np.repeat(np.eye(4)[None], 3, axis=0)
    mats[2, 0, 0] = -1.0
    with pytest.raises(sthr.InvalidSceneError, match="'Box'.*frame 3.*mirrored"):
        add_box(sthr.Scene(frame_start=1, frame_count=3), world_from_object=mats)
