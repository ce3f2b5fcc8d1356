"""sthr.Settings: keywords, attributes, presets, to_dict."""

from __future__ import annotations

import copy
import math

import pytest

import sthr

FIELDS = [
    "method", "order", "threshold", "min_area_fraction", "transfer_cutoff", "max_iterations",
    "tolerance", "space_points", "time_points", "visibility_points", "threads",
    "smoothing_angle", "max_time_level", "memory_budget_mb", "clustering",
    "clustering_min_faces", "skip_constant_kernels", "shaft_culling", "final_gather",
    "gather_tolerance", "leaf_shapes",
]


def test_defaults():
    s = sthr.Settings()
    assert s.method == "space_time"
    assert s.order == 2
    assert s.max_time_level is None and s.memory_budget_mb is None
    assert math.isclose(s.smoothing_angle, math.radians(30))


def test_to_dict_has_every_field_and_round_trips():
    s = sthr.Settings(method="frame_by_frame", order=1, threshold=0.3, threads=1,
                      max_time_level=5, memory_budget_mb=512.0)
    d = s.to_dict()
    assert sorted(d) == sorted(FIELDS)
    assert d["method"] == "frame_by_frame" and d["max_time_level"] == 5
    assert sthr.Settings(**d) == s
    assert sthr.Settings(**sthr.Settings().to_dict()) == sthr.Settings()


def test_every_field_is_a_keyword_and_attribute():
    values = {
        "method": "frame_by_frame", "order": 3, "threshold": 0.07, "min_area_fraction": 1e-3,
        "transfer_cutoff": 0.1, "max_iterations": 12, "tolerance": 1e-3, "space_points": 4,
        "time_points": 6, "visibility_points": 3, "threads": 2, "smoothing_angle": 0.25,
        "max_time_level": 4, "memory_budget_mb": 100.0, "clustering": True,
        "clustering_min_faces": 50, "skip_constant_kernels": False, "shaft_culling": False,
        "final_gather": True, "gather_tolerance": 0.5, "leaf_shapes": True,
    }
    assert sorted(values) == sorted(FIELDS)
    s = sthr.Settings(**values)
    t = sthr.Settings()
    for k, v in values.items():
        assert getattr(s, k) == v, k
        setattr(t, k, v)
    assert s == t
    t.max_time_level = None
    t.memory_budget_mb = None
    assert t.max_time_level is None and t.memory_budget_mb is None


def test_presets_are_ordered():
    preview, default, production = sthr.Settings.preview(), sthr.Settings(), sthr.Settings.production()
    assert preview.threshold > default.threshold > production.threshold
    assert preview.min_area_fraction >= default.min_area_fraction >= production.min_area_fraction
    assert preview != production


def test_copy_is_independent():
    s = sthr.Settings()
    for c in (s.copy(), copy.copy(s), copy.deepcopy(s)):
        c.order = 1
        assert s.order == 2


def test_repr_lists_fields():
    r = repr(sthr.Settings())
    assert r.startswith("sthr.Settings(")
    for f in FIELDS:
        assert f + "=" in r
