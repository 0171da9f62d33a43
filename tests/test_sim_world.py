"""Vector worlds (sim.world): segment and waypoint arrays are shape-checked, never silently regrouped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall.sim.world import MovingBox, SegmentWorld, point_segment_distance


def test_segment_world_refuses_a_2x6_array():
    # 12 numbers reshape into (3, 4) without complaint: the shape is checked first
    with pytest.raises(ValueError, match=r"SegmentWorld\.segments must have shape \(n, 4\).*got shape \(2, 6\)"):
        SegmentWorld(np.arange(12.0).reshape(2, 6))


@pytest.mark.parametrize("bad", [np.zeros((3, 3)), np.zeros(4), np.zeros((1, 2, 4)), [[0, 0, 1]], [[0, 0, 1, "a"]]])
def test_segment_world_refuses_other_shapes(bad):
    with pytest.raises(ValueError, match=r"SegmentWorld\.segments must"):
        SegmentWorld(bad)


def test_segment_world_keeps_n_by_4_and_empty_inputs():
    seg = np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 1.0, 0.0], [1.0, 0.0, 1.0, 2.0]])  # the middle one has length 0
    w = SegmentWorld(seg)
    np.testing.assert_array_equal(w.segments, seg[[0, 2]])
    for empty in ([], np.zeros((0, 4)), np.zeros(0)):
        assert SegmentWorld(empty).segments.shape == (0, 4)
    assert w.distance(np.array([[0.5, -1.0], [3.0, 2.0]])).tolist() == [1.0, 2.0]
    assert SegmentWorld([]).distance(np.array([[0.0, 0.0]]))[0] == math.inf


def test_polylines_and_distance_refuse_wrong_shapes():
    with pytest.raises(ValueError, match=r"a polyline must have shape \(n, 2\).*got shape \(2, 3\)"):
        SegmentWorld.from_polylines([[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]])
    with pytest.raises(ValueError, match=r"segments must have shape \(n, 4\).*got shape \(2, 6\)"):
        point_segment_distance(np.zeros((1, 2)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"points must have shape \(k, 2\).*got shape \(2, 3\)"):
        point_segment_distance(np.zeros((2, 3)), np.zeros((1, 4)))
    closed = SegmentWorld.from_polylines([[(0, 0), (2, 0), (2, 1)]], closed=True)
    np.testing.assert_array_equal(closed.segments, [[0, 0, 2, 0], [2, 0, 2, 1], [2, 1, 0, 0]])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"path": np.zeros((2, 6))}, r"MovingBox\.path must have shape \(n, 3\).*got shape \(2, 6\)"),
    ({"path": ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0))}, r"MovingBox\.path must have shape \(n, 3\)"),
    ({"path": ((0.0, 1.0, 1.0), (0.0, 2.0, 1.0))}, r"increasing times"),
    ({"path": ((0.0, 1.0, 1.0), (1.0, 2.0, 1.0)), "size": (0.4, math.nan)}, r"MovingBox\.size\[1\] must be"),
    ({"path": ((0.0, 1.0, 1.0), (1.0, 2.0, 1.0)), "size": (math.inf, 0.4)}, r"MovingBox\.size\[0\] must be"),
    ({"path": ((0.0, 1.0, 1.0), (1.0, 2.0, 1.0)), "size": (0.0, 0.4)}, r"MovingBox\.size\[0\] must be > 0"),
    ({"path": ((0.0, 1.0, 1.0), (1.0, 2.0, 1.0)), "size": 0.4}, r"MovingBox\.size must be two numbers"),
])
def test_moving_box_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MovingBox(**kwargs)
