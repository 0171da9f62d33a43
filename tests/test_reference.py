"""The reference path at the desired distance from the followed wall (mpc_wall.reference), on analytic scans."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import mpc_wall.reference as reference_module
from mpc_wall.config import REFERENCE_METHODS, FollowerConfig, ReferenceConfig
from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import Scan, parse_scan
from mpc_wall.reference import REASONS, ReferencePath, invalid_path, reference_path, stop_speed
from mpc_wall.safety import StoppingDistance
from tests.scans import beam_angles, box_segments, corner_scan, ray_to_line, wall_scan

VEH = VehicleParams()
CFG = ReferenceConfig()
TOL = CFG.clearance_tolerance
#: both ways of tracing the path (ReferenceConfig.method): every geometric test runs on each
METHOD_CFGS = {m: replace(CFG, method=m) for m in REFERENCE_METHODS}
_CURRENT = {"cfg": CFG}


@pytest.fixture(autouse=True, params=REFERENCE_METHODS)
def method_cfg(request):
    """The ReferenceConfig path_of uses by default in this test (each method in turn; a test of one method's own
    behaviour parametrizes this fixture indirectly with that method)."""
    cfg = METHOD_CFGS[request.param]
    _CURRENT["cfg"] = cfg
    yield cfg
    _CURRENT["cfg"] = CFG


def ray_to_segments(angles, segments):
    """Range [m] along each beam from the origin to the nearest of the segments (x0, y0, x1, y1) (inf: none)."""
    c, s = np.cos(angles), np.sin(angles)
    r = np.full(angles.shape, np.inf)
    for x0, y0, x1, y1 in segments:
        ex, ey = x1 - x0, y1 - y0
        den = c * ey - s * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (x0 * ey - y0 * ex) / den
            u = (x0 * s - y0 * c) / den
        hit = (np.abs(den) > 1e-12) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
        r = np.where(hit & (t < r), t, r)
    return r


def mirrored(segments, side):
    """Segments drawn for a wall on the right (side -1), mirrored to the left for side +1."""
    return list(segments) if side < 0 else [(x0, -y0, x1, -y1) for x0, y0, x1, y1 in segments]


def path_of(ranges, a0, inc, side, d=1.0, velocity=None, cfg=None, **kw):
    scan = parse_scan(ranges, a0, inc, range_max=30.0, **kw)
    return reference_path(scan, side, d, VEH, cfg if cfg is not None else _CURRENT["cfg"], velocity=velocity)


def seg_distance(p, a, b):
    """Distance [m] of points p (n, 2) to the segment a-b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.hypot(*(p - (a + t[:, None] * ab)).T)


# -- straight wall ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("increment_sign", [1, -1])
@pytest.mark.parametrize(("wall", "d"), [(1.0, 1.0), (1.6, 0.7), (0.5, 0.3)])
def test_straight_wall_gives_the_parallel_line_at_d(n, side, increment_sign, wall, d):
    angles, a0, inc = beam_angles(n)
    r = wall_scan(angles, wall, 0.0, side)
    if increment_sign < 0:  # a clockwise scanner: the same beams listed the other way round
        r, a0, inc = r[::-1], a0 + inc * (n - 1), -inc
    p = path_of(r, a0, inc, side, d)
    assert p.valid and p.reason == "ok"
    # the line y = side (wall - d), parallel to the wall, from beside the car forwards
    assert np.max(np.abs(p.xy[:, 1] - side * (wall - d))) < 0.01
    assert p.xy[0, 0] == pytest.approx(-VEH.lidar_x, abs=0.2)
    assert p.xy[-1, 0] > 4.0
    assert np.all(np.diff(p.xy[:, 0]) > 0.0)
    assert np.max(np.abs(p.kappa)) < 0.02
    assert p.s[0] == 0.0 and p.s[-1] == pytest.approx(p.xy[-1, 0] - p.xy[0, 0], rel=1e-3)
    # nothing in the way and the end at the sensor's range limit: no stop, the configured cap
    assert p.stop_s == math.inf
    assert np.allclose(p.v_max, VEH.max_speed, rtol=0.0, atol=1e-9)


def test_oblique_wall_path_stays_at_d():
    angles, a0, inc = beam_angles(1081)
    wall_angle = math.radians(15.0)
    p = path_of(wall_scan(angles, 1.2, wall_angle, -1), a0, inc, -1, 1.0)
    assert p.valid
    # distance to the wall line n . q = c (n from the LiDAR to the wall)
    nx, ny = math.sin(wall_angle), -math.cos(wall_angle)
    dist = 1.2 - (p.xy @ np.array([nx, ny]))
    assert np.max(np.abs(dist - 1.0)) < 0.01


def test_noisy_and_dropout_ridden_scan():
    rng = np.random.default_rng(7)
    for n, noise in ((100, 0.02), (1081, 0.02), (1081, 0.01)):
        angles, a0, inc = beam_angles(n)
        r = wall_scan(angles, 1.0, 0.0, -1) + rng.normal(0.0, noise, n)
        r[rng.random(n) < 0.08] = np.nan
        r[rng.random(n) < 0.04] = np.inf
        p = path_of(r, a0, inc, -1, 1.0)
        assert p.valid
        assert np.max(np.abs(p.xy[:, 1])) < 0.06  # within ~3 sigma of the noise after smoothing
        assert p.xy[-1, 0] > 3.0
        assert np.all(np.isfinite(p.v_max)) and np.all(p.v_max > 0.0)


# -- corners, doorways, walls ending ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
def test_inside_corner_path_bends_away_before_the_wall_ahead(n, side):
    angles, a0, inc = beam_angles(n)
    front = 5.0
    p = path_of(corner_scan(angles, 1.0, front, side), a0, inc, side, 1.0)
    assert p.valid
    # offsets within d of the wall ahead are dropped: the path never comes closer to it than d - tol
    assert np.max(p.xy[:, 0]) <= front - 1.0 + TOL
    # ... it turns away from the followed wall (towards -side) and goes on along the wall ahead
    assert -side * p.xy[-1, 1] > 1.5
    assert np.abs(p.xy[-1, 0] - (front - 1.0)) < 0.05
    # the bend starts before the corner of the offsets (4, 0) and the path keeps >= d - tol from the side wall
    bend = np.flatnonzero(np.abs(p.xy[:, 1]) > 0.05)[0]
    assert p.xy[bend, 0] < front - 1.0 - 0.5
    assert np.min(1.0 + side * -p.xy[:, 1]) >= 1.0 - TOL
    # the corner is rounded to a radius the car can drive (curvature <= 1 / R_min, a little slack)
    assert np.max(np.abs(p.kappa)) <= 1.05 / VEH.min_turning_radius
    assert np.sign(p.kappa[np.argmax(np.abs(p.kappa))]) == -side


@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
def test_outside_corner_path_rounds_the_wall_end(n, side):
    angles, a0, inc = beam_angles(n)
    end = np.array([2.5, side * 1.0])
    # the followed wall ends at x = 2.5 and turns away; the far wall of the new corridor 3 m on
    segs = mirrored([(-10.0, -1.0, 2.5, -1.0), (2.5, -1.0, 2.5, -10.0), (-10.0, 2.0, 5.5, 2.0), (5.5, 2.0, 5.5, -10.0)],
                    side)
    r = ray_to_segments(angles, segs)
    p = path_of(r, a0, inc, side, 1.0)
    assert p.valid
    # the wall's end as the beams see it: its last return before the corner
    scan = parse_scan(r, a0, inc)
    pts = np.column_stack((scan.x, scan.y))
    on_wall = (np.abs(pts[:, 1] - end[1]) < 0.01) & (pts[:, 0] <= end[0] + 0.01)
    last = pts[on_wall][np.argmax(pts[on_wall, 0])]
    assert np.linalg.norm(last - end) < 0.4
    beyond = p.xy[:, 0] > last[0] + 0.2
    assert beyond.any()  # it goes round the end ...
    # ... at the desired distance from it, turning towards the followed side
    clearance = np.min(np.hypot(p.xy[beyond, None, 0] - pts[:, 0], p.xy[beyond, None, 1] - pts[:, 1]), axis=1)
    assert np.all(np.abs(clearance - 1.0) <= TOL + 0.01)
    assert np.all(np.abs(np.hypot(*(p.xy[beyond] - last).T) - 1.0) <= TOL + 0.01)
    assert side * (p.xy[-1, 1] - p.xy[0, 1]) > 0.5
    assert np.sign(np.mean(p.kappa[beyond])) == side
    # it ends on the hidden side of the wall end, near: where the car cannot see on, a stop point
    assert p.stop_s == pytest.approx(p.s[-1])
    assert p.v_max[-1] == 0.0


@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize(("gap", "d"), [(0.9, 1.0), (0.9, 0.3), (2.0, 1.0)])
def test_doorway_the_path_goes_on(n, gap, d):
    angles, a0, inc = beam_angles(n)
    x0 = 2.0
    room = [(-10.0, -1.0, x0, -1.0), (x0 + gap, -1.0, 20.0, -1.0), (x0, -1.0, x0, -4.0),
            (x0 + gap, -1.0, x0 + gap, -4.0), (x0 - 1.0, -4.0, x0 + gap + 2.0, -4.0), (-10.0, 2.5, 20.0, 2.5)]
    p = path_of(ray_to_segments(angles, room), a0, inc, -1, d)
    assert p.valid
    line = -1.0 + d
    # past the doorway along the wall, not into the room
    assert p.xy[-1, 0] > x0 + gap + 1.0
    assert np.abs(p.xy[-1, 1] - line) < 0.02
    # a dip no deeper than the gap allows: the eroded free space of two jambs gap apart (and no more
    # than 5 cm where the gap is bridged)
    dip = line - np.min(p.xy[:, 1])
    allowed = d - math.sqrt(max(d * d - (gap / 2.0) ** 2, 0.0)) if gap < 2.0 * d else 0.0
    assert dip <= allowed + 0.05


def _t_junction(side, stub_closed=True):
    """The car 1 m before a T-junction: a corridor along x (followed wall at y = -1, the other at y = +1.5, drawn
    for side -1 and mirrored) whose followed wall turns away at x = 1 into a 2 m wide branch (x = 1 .. 3)
    running to -y; straight ahead the followed wall's line goes on from x = 3: to x = 4.5, where a wall closes
    the corridor (the stub of a T-junction), or on to x = 20 (stub_closed False: a side opening)."""
    end = 4.5 if stub_closed else 20.0
    segs = [(-10.0, -1.0, 1.0, -1.0), (1.0, -1.0, 1.0, -12.0), (3.0, -12.0, 3.0, -1.0), (3.0, -1.0, end, -1.0),
            (-10.0, 1.5, end, 1.5)]
    if stub_closed:
        segs.append((4.5, -1.0, 4.5, 1.5))
    return mirrored(segs, side)


_net_turn = reference_module._net_turn  # heading at the path's end minus at its start [rad]


@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("d", [0.5, 0.8])
def test_at_a_t_junction_the_path_turns_into_the_branch_not_the_closed_stub_ahead(n, side, d):
    angles, a0, inc = beam_angles(n)
    cfg = _CURRENT["cfg"]
    ranges = ray_to_segments(angles, _t_junction(side))
    scan = parse_scan(ranges, a0, inc, range_max=30.0)
    # the gap from the corner to the stub's wall is one a doorway's bridge closes (2 m <= bridge_gap): the path
    # along that bridge (the body of reference_path, before the choice) runs into the closed stub, round its end
    info = {}
    bridged = reference_module._reference_path(scan, side, d, VEH, cfg, None, None, None, info)
    assert info["bridges"] >= 1 and bridged.valid
    assert -side * _net_turn(bridged.xy) > reference_module.LEADS_BACK  # away from the followed side
    along = path_of(ranges, a0, inc, side, d)
    assert along.valid
    # the path taken is the one without bridges: it rounds the corner towards the followed side, into the
    # branch, and stays out of the stub
    unbridged = path_of(ranges, a0, inc, side, d, cfg=replace(cfg, bridge_gap=0.0))
    np.testing.assert_allclose(along.xy, unbridged.xy)
    assert side * _net_turn(along.xy) > 0.5
    assert np.all(along.xy[:, 0] < 3.0 - 0.5 * VEH.width)
    # the same opening with the followed wall going on beyond it (a side opening): the bridge is kept, past it
    p_open = path_of(ray_to_segments(angles, _t_junction(side, stub_closed=False)), a0, inc, side, d)
    assert p_open.valid
    assert p_open.xy[-1, 0] > 4.5
    assert np.all(np.abs(p_open.xy[:, 1] - side * (1.0 - d)) < 0.1)


@pytest.mark.parametrize("n", [100, 1081])
@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("d", [0.5, 0.7, 0.9])
@pytest.mark.parametrize("bend", ["outside", "inside"])
def test_a_doorway_before_a_corner_keeps_its_bridge(n, side, d, bend):
    """A 2 m doorway (x = 0.5 .. 2.5, a room 3 m deep behind it) in the followed wall, then the corridor turns:
    towards the followed side (an outside corner at x = 4.5) or away from it (an inside corner, a wall across at
    x = 7). The path goes on past the doorway (never into the room) and round the corner: both paths, with and
    without the bridge, turn about 90 deg there, and the room is no better way on (found by the review)."""
    angles, a0, inc = beam_angles(n)
    room = [(-1.5, -1.0, -1.5, -4.0), (-1.5, -4.0, 3.0, -4.0), (3.0, -4.0, 3.0, -1.0)]
    if bend == "outside":
        segs = [(-10.0, -1.0, 0.5, -1.0), (2.5, -1.0, 4.5, -1.0), (4.5, -1.0, 4.5, -12.0), (-10.0, 1.5, 7.0, 1.5),
                (7.0, 1.5, 7.0, -12.0)] + room
    else:
        segs = [(-10.0, -1.0, 0.5, -1.0), (2.5, -1.0, 7.0, -1.0), (7.0, -1.0, 7.0, 12.0), (-10.0, 1.5, 4.5, 1.5),
                (4.5, 1.5, 4.5, 12.0)] + room
    p = path_of(ray_to_segments(angles, mirrored(segs, side)), a0, inc, side, d)
    assert p.valid
    # never into the room: nothing beyond the followed wall's line where the doorway is
    in_door = (p.xy[:, 0] > 0.5) & (p.xy[:, 0] < 2.5)
    assert np.all(side * p.xy[in_door, 1] < 1.0 - d + 0.1)
    assert p.xy[:, 0].max() > 3.0  # past the doorway


@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("d", [0.5, 0.8])
def test_glass_the_scan_sees_through_keeps_its_bridge(side, d):
    """A glass pane (3.5 m of the followed wall without a return, x = 0.5 .. 4) with a room behind it that the scan
    shows open beyond (its back wall 6 m behind, past the path's reach): the path goes on along the pane's line."""
    angles, a0, inc = beam_angles(1081)
    segs = [(-10.0, -1.0, 0.5, -1.0), (4.0, -1.0, 20.0, -1.0), (0.5, -1.0, 0.5, -7.0), (4.0, -1.0, 4.0, -7.0),
            (0.5, -7.0, 4.0, -7.0), (-10.0, 1.5, 20.0, 1.5)]
    p = path_of(ray_to_segments(angles, mirrored(segs, side)), a0, inc, side, d)
    assert p.valid
    assert p.xy[-1, 0] > 4.0
    assert np.all(np.abs(p.xy[:, 1] - side * (1.0 - d)) < 0.1)


@pytest.mark.parametrize("method_cfg", ["offsets"], indirect=True)  # the default method, the suite's scan
def test_a_recorded_glass_pane_keeps_its_bridge_where_the_room_behind_looks_open():
    """A scan recorded by the generalisation suite (tests/data: texture-0001/kinematic/0 of seed 0 at 15.15 s, a
    glass pane in the followed wall and the room behind it seen open). The path along the bridge ends at a stop
    3.7 m on; the one without bridges is open, into the room, and turns away from the followed side more (in
    and out again round the room's walls): the bridge is kept. An earlier rule that took the path that went
    farther drove the car through the pane."""
    data = json.loads((Path(__file__).parent / "data" / "texture0001_glass_scan.json").read_text())
    r, a = np.array(data["ranges"]), np.array(data["angles"])
    scan = Scan(r, a, r * np.cos(a), r * np.sin(a), data["n_beams"], data["first_angle"], data["last_angle"])
    veh = VehicleParams(wheelbase=0.325, max_steering_angle=0.34, max_steering_rate=3.2, max_speed=4.0, max_accel=3.0,
                        max_decel=4.0, lidar_x=0.287, lidar_y=0.0, width=0.3, length=0.55, rear_overhang=0.1,
                        steering_time_constant=0.05)
    stopping = StoppingDistance(model="physics", min_distance=0.3, time_gain=0.5, d0=0.2, reaction_time=0.15,
                                brake_decel=3.0)
    kw = {"stopping": stopping, "velocity": 3.61}
    p = reference_path(scan, 1, 0.95, veh, CFG, **kw)
    bridged = reference_module._reference_path(scan, 1, 0.95, veh, CFG, stopping, 3.61, None, {})
    unbridged = reference_path(scan, 1, 0.95, veh, replace(CFG, bridge_gap=0.0), **kw)
    assert p.valid and bridged.valid and unbridged.valid
    # the situation: the bridged path stops, the other does not and goes farther, turning away more
    assert math.isfinite(bridged.stop_s) and unbridged.stop_s > bridged.stop_s
    assert -_net_turn(unbridged.xy) > -_net_turn(bridged.xy)
    np.testing.assert_allclose(p.xy, bridged.xy)


@pytest.mark.parametrize("method_cfg", ["walk"], indirect=True)  # the walk's own behaviour
@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize(("n", "depth"), [(100, 0.25), (1081, 0.25), (1081, 0.4)])
def test_the_path_goes_round_a_pillar_on_the_wall_and_on_along_the_wall(n, side, depth):
    """A pillar standing out of the followed wall (the corner of a room, a cabinet): the path rounds it at d
    and comes back to the wall's offset beyond it, as one path (the offsets' links ended at such a step in
    the suite's building maps: a path too short to drive, then the seed's law)."""
    angles, a0, inc = beam_angles(n)
    d = 0.8
    x0, x1 = 2.0, 2.6
    segs = mirrored([(-10.0, -1.2, x0, -1.2), (x0, -1.2, x0, -1.2 + depth), (x0, -1.2 + depth, x1, -1.2 + depth),
                     (x1, -1.2 + depth, x1, -1.2), (x1, -1.2, 20.0, -1.2), (-10.0, 2.5, 20.0, 2.5)], side)
    r = ray_to_segments(angles, segs)
    p = path_of(r, a0, inc, side, d)
    assert p.valid and p.reason == "ok"
    assert p.xy[-1, 0] > x1 + 2.0  # on past the pillar
    scan = parse_scan(r, a0, inc, range_max=30.0)
    pts = np.column_stack((scan.x, scan.y))
    followed = side * pts[:, 1] > 0.0
    near = np.min(np.hypot(p.xy[:, None, 0] - pts[followed, 0], p.xy[:, None, 1] - pts[followed, 1]), axis=1)
    assert np.all(near >= d - TOL - 0.01)  # never closer than d to the wall or the pillar
    # ... and it goes back to the wall's offset beyond the pillar (where the wall is seen again)
    beyond = p.xy[:, 0] > x1 + 2.0
    assert np.all(np.abs(side * p.xy[beyond, 1] - (1.2 - d)) < 0.03)  # (the curvature smoothing's tail)


@pytest.mark.parametrize("method_cfg", ["walk"], indirect=True)  # the walk's own behaviour
@pytest.mark.parametrize("side", [-1, 1])
def test_a_half_open_door_pointing_at_the_car_is_walked_round_not_a_dead_end(side):
    """A plate standing out of the followed wall at an acute angle towards the car (a door opened into the
    corridor, a sign): its offset and the wall's cut each other in the acute angle, and the path leads out of
    it along the plate's face towards its tip, at d from both."""
    angles, a0, inc = beam_angles(1081)
    d = 1.0
    segs = mirrored([(-10.0, -1.5, 10.0, -1.5), (3.0, -1.5, 1.8, 0.0), (-10.0, 2.5, 10.0, 2.5)], side)
    r = ray_to_segments(angles, segs)
    p = path_of(r, a0, inc, side, d)
    assert p.valid and p.length > 1.5
    # it turns away from the followed side, towards the plate's tip, keeping d from the plate and the wall
    assert -side * p.xy[-1, 1] > 0.5
    plate = np.array([[3.0, -1.5], [1.8, 0.0]]) * np.array([1.0, -side])
    assert np.all(seg_distance(p.xy, plate[0], plate[1]) >= d - TOL - 0.01)


@pytest.mark.parametrize("method_cfg", ["walk"], indirect=True)  # the walk's own behaviour
@pytest.mark.parametrize("side", [-1, 1])
def test_in_a_bend_narrower_than_2d_the_outer_wall_ahead_does_not_push_the_path(side):
    """A corridor bending towards the followed side, 1.5 m wide, d = 1 m: the outer wall of the bend rises ahead of
    the car across the path's tangent; it faces the followed wall and only needs the body's clearance, so the
    path stays on the circle at d from the followed wall (it was pushed off it and cut short)."""
    angles, a0, inc = beam_angles(1081)
    rc, r_in, r_out, d = 4.0, 3.4, 4.9, 1.0
    phi = np.linspace(-1.2, 1.6, 400)

    def arc(radius):
        pts = np.column_stack((radius * np.sin(phi), rc - radius * np.cos(phi)))
        return [(a[0], a[1], b[0], b[1]) for a, b in zip(pts[:-1], pts[1:], strict=True)]

    segs = [(x0, side * y0, x1, side * y1) for x0, y0, x1, y1 in arc(r_in) + arc(r_out)]
    p = path_of(ray_to_segments(angles, segs), a0, inc, side, d)
    assert p.valid and p.length > 2.5
    radius = np.hypot(p.xy[:, 0], p.xy[:, 1] - side * rc)
    # on the circle while the followed wall is in view (it is seen up to its tangent point, ~2.1 m away) ...
    assert np.all(np.abs(radius[p.s < 2.0] - (r_in + d)) < 0.03)
    # ... and never pushed towards it by the outer wall
    assert np.all(radius >= r_in + d - 0.03)


def test_circle_wall_curvature_is_one_over_radius_minus_d():
    radius, d = 3.0, 1.0
    angles, a0, inc = beam_angles(1081)
    # a circular wall round (0, radius - 1): the LiDAR 1 m inside it, the wall on the right, bending left
    th = np.linspace(-math.pi, math.pi, 721)
    cx, cy = 0.0, radius - 1.0
    segs = [(cx + radius * math.cos(a), cy + radius * math.sin(a), cx + radius * math.cos(b), cy + radius * math.sin(b))
            for a, b in zip(th[:-1], th[1:], strict=True)]
    p = path_of(ray_to_segments(angles, segs), a0, inc, -1, d)
    assert p.valid and p.length > 2.0
    mid = (p.s > 0.5) & (p.s < p.s[-1] - 0.5)
    assert np.median(p.kappa[mid]) == pytest.approx(1.0 / (radius - d), rel=0.05)
    assert np.all(np.abs(np.hypot(p.xy[:, 0] - cx, p.xy[:, 1] - cy) - (radius - d)) < 0.03)


# -- speed profile ---------------------------------------------------------------------------------------------
def test_speed_drops_before_a_sharp_bend_not_in_it():
    angles, a0, inc = beam_angles(1081)
    p = path_of(corner_scan(angles, 1.0, 5.0, -1), a0, inc, -1, 1.0, velocity=4.0)
    i_bend = int(np.argmax(np.abs(p.kappa)))
    v_bend = math.sqrt(CFG.lateral_accel / abs(p.kappa[i_bend]))
    assert p.v_max[i_bend] <= v_bend + 1e-9
    assert p.v_max[0] == pytest.approx(4.0)
    # decelerating towards the bend at most at cfg.decel: v^2 falls by <= 2 a ds per step
    before = slice(0, i_bend + 1)
    dv2 = np.diff(p.v_max[before] ** 2)
    assert np.all(dv2 >= -2.0 * CFG.decel * np.diff(p.s[before]) - 1e-9)
    assert np.all(np.diff(p.v_max[before]) <= 1e-12)  # non-increasing into the bend
    assert p.v_max[i_bend] < 0.6 * p.v_max[0]


def test_speed_drops_to_stop_before_the_path_is_blocked():
    # a dead end 3 m wide: the path turns along the wall ahead and ends d before the far wall
    angles, a0, inc = beam_angles(1081)
    r = np.minimum(corner_scan(angles, 1.0, 4.0, -1), ray_to_line(angles, 0.0, 1.0, 2.0))
    p = path_of(r, a0, inc, -1, 1.0, velocity=4.0)
    assert p.valid
    assert math.isfinite(p.stop_s) and p.stop_s == pytest.approx(p.s[-1])
    assert p.xy[-1, 1] <= 2.0 - 1.0 + TOL  # the far wall cuts the path at d
    stopping = StoppingDistance()
    bumper = VEH.front_overhang
    expected = stop_speed(stopping, p.stop_s - p.s - bumper)
    assert np.all(p.v_max <= expected + 1e-9)
    assert p.v_max[-1] == 0.0 and p.v_max[0] < 4.0
    # at each point the car can still stop with its bumper before the stop point
    for s, v in zip(p.s, p.v_max, strict=True):
        if v > 0.0:
            assert s + bumper + stopping.distance(v) <= p.stop_s + 1e-6


def test_speed_drops_before_an_obstacle_beside_the_wall():
    # a box in the lane, 0.8 m from the followed wall (less than 2 d): the path turns round its free side and
    # ends behind it, where the car cannot see: a stop point, the profile falls to 0 before it
    angles, a0, inc = beam_angles(1081)
    box = [(3.0, -0.2, 3.4, -0.2), (3.0, 0.2, 3.4, 0.2), (3.0, -0.2, 3.0, 0.2), (3.4, -0.2, 3.4, 0.2)]
    r = ray_to_segments(angles, [(-10.0, -1.0, 20.0, -1.0), (-10.0, 3.0, 20.0, 3.0), *box])
    p = path_of(r, a0, inc, -1, 1.0, velocity=3.0)
    assert p.valid
    assert np.max(p.xy[:, 0]) < 3.4  # not past the box
    assert np.min(np.hypot(p.xy[:, 0] - 3.0, p.xy[:, 1] - 0.2)) >= 1.0 - TOL - 0.01
    assert math.isfinite(p.stop_s) and p.v_max[-1] == 0.0
    assert p.v_max[0] == pytest.approx(3.0)
    bound = stop_speed(StoppingDistance(), p.stop_s - p.s - VEH.front_overhang)
    assert np.all(p.v_max <= bound + 1e-9)
    assert np.max(p.v_max[p.s > p.stop_s - 1.0]) < 1.5


def test_path_ending_where_the_car_stands_is_no_path():
    # a wall across the lane 1 m ahead of the rear axle with d = 1: the offsets stop at the car
    angles, a0, inc = beam_angles(1081)
    r = np.minimum(wall_scan(angles, 1.0, 0.0, -1), ray_to_line(angles, 1.0, 0.0, 0.75))
    r = np.minimum(r, ray_to_line(angles, 0.0, 1.0, 0.9))
    p = path_of(r, a0, inc, -1, 1.0)
    assert not p.valid and p.reason in ("too_short", "no_offset")


def test_stop_speed_inverts_the_stopping_distance():
    for model in (StoppingDistance(), StoppingDistance(model="seed"), StoppingDistance(d0=0.0, reaction_time=0.0)):
        for v in (0.0, 0.3, 1.0, 2.5, 4.0):
            dist = model.distance(v)
            assert float(stop_speed(model, np.array([dist]))[0]) == pytest.approx(v, abs=1e-9) or (
                model.model == "seed" and v * model.time_gain < model.min_distance)
        assert float(stop_speed(model, np.array([-1.0]))[0]) == 0.0


# -- no wall -------------------------------------------------------------------------------------------------------
def test_no_returns_one_return_wrong_side_give_invalid_paths():
    angles, a0, inc = beam_angles(1081)
    assert path_of(np.full(1081, np.nan), a0, inc, -1).reason == "no_returns"
    one = np.full(1081, np.inf)
    one[200] = 1.0
    p = path_of(one, a0, inc, -1)
    assert not p.valid and p.reason == "no_wall"
    # a wall on the left only, the right one followed (its part ahead on the left is no followed wall)
    p = path_of(wall_scan(angles, 1.0, 0.0, 1), a0, inc, -1)
    assert not p.valid and p.reason in ("no_wall", "no_offset")
    for q in (p, path_of(one, a0, inc, -1)):
        assert q.xy.shape == (0, 2) and q.s.shape == q.kappa.shape == q.v_max.shape == (0,)


def test_never_raises_on_scan_content():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(3, 1200))
        angles, a0, inc = beam_angles(n, fov=float(rng.uniform(0.5, 2.0 * math.pi)))
        r = rng.choice([rng.uniform(0.01, 12.0, n), np.full(n, 2.0), rng.uniform(0.0, 0.5, n)])
        r = np.where(rng.random(n) < rng.uniform(0.0, 0.5), rng.choice([np.nan, np.inf, -1.0, 0.0]), r)
        side = int(rng.choice([-1, 1]))
        d = float(rng.uniform(0.1, 2.0))
        p = path_of(r, a0, inc, side, d, velocity=float(rng.uniform(0.0, 4.0)))
        assert p.reason in REASONS
        if p.valid:
            assert np.all(np.isfinite(p.xy)) and np.all(np.isfinite(p.kappa))
            assert np.all((p.v_max >= 0.0) & (p.v_max <= VEH.max_speed))
            assert np.all(np.diff(p.s) >= 0.0)


# -- the dataclasses --------------------------------------------------------------------------------------------
def test_reference_path_validates_its_fields():
    e = np.zeros(0)
    assert invalid_path("no_wall").valid is False
    with pytest.raises(ValueError, match="ReferencePath.xy"):
        ReferencePath(np.zeros((3, 3)), np.zeros(3), np.zeros(3), np.zeros(3), True, "ok")
    with pytest.raises(ValueError, match="ReferencePath.kappa"):
        ReferencePath(np.zeros((3, 2)), np.zeros(3), np.zeros(2), np.zeros(3), True, "ok")
    with pytest.raises(ValueError, match="ReferencePath.reason"):
        ReferencePath(np.zeros((0, 2)), e, e, e, False, "because")
    with pytest.raises(ValueError, match="ReferencePath.xy"):
        ReferencePath(np.zeros((1, 2)), np.zeros(1), np.zeros(1), np.zeros(1), True, "ok")
    with pytest.raises(ValueError, match="ReferencePath.stop_s"):
        ReferencePath(np.zeros((0, 2)), e, e, e, False, "no_wall", stop_s=math.nan)


@pytest.mark.parametrize(("field", "value"), [
    ("max_range", 0.0), ("point_spacing", -0.1), ("sector_max", 4.0), ("ahead_angle", 1.6), ("lateral_accel", 0.0),
    ("normal_points", 0), ("normal_points", 1.5), ("curvature_passes", -1), ("max_length", 0.2), ("decel", math.nan),
    ("max_incidence", 1.6), ("fan_angle", 4.0), ("bridge_gap", -1.0), ("method", "spline"), ("method", None),
])
def test_reference_config_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=f"ReferenceConfig.{field}"):
        ReferenceConfig(**{field: value})


def test_follower_config_has_reference_and_pursuit():
    cfg = FollowerConfig(controller="pp")
    assert isinstance(cfg.reference, ReferenceConfig)
    with pytest.raises(ValueError, match="FollowerConfig.reference"):
        FollowerConfig(reference=object())
    with pytest.raises(ValueError, match="FollowerConfig.pursuit"):
        FollowerConfig(pursuit=ReferenceConfig())


def test_rejects_bad_arguments():
    angles, a0, inc = beam_angles(100)
    scan = parse_scan(wall_scan(angles, 1.0, 0.0, -1), a0, inc)
    with pytest.raises(ValueError, match="side"):
        reference_path(scan, 0, 1.0, VEH, CFG)
    with pytest.raises(ValueError, match="desired_distance"):
        reference_path(scan, -1, 0.0, VEH, CFG)


@pytest.mark.parametrize("far_wall", [False, True])
@pytest.mark.parametrize("heading", [0.0, 0.5, -0.5])
def test_a_path_ending_ahead_leaves_the_car_where_it_stands_room_to_move(heading, far_wall, method_cfg):
    """The too-short rule is judged where the car stands on the path (its rear axle's station), not at the
    path's first point: for every wall ahead (an inside corner; with a far wall, a dead end), at any distance and
    with the car turned on the path, a valid path with its stop at its end lets the car start from its own
    station at >= MIN_PATH_SPEED. (The walk goes on along the wall ahead of an open corner instead of ending:
    there it must lead away from the followed side, along that wall.)"""
    from mpc_wall.reference import MIN_PATH_SPEED

    angles, a0, inc = beam_angles(1081)
    stopping = StoppingDistance()
    seen = 0
    for ahead in np.arange(0.8, 3.01, 0.1):
        # the followed wall on the right, a wall ahead; with far_wall the far wall on the left: a dead end
        r = np.minimum(wall_scan(angles, 0.7, heading, -1), ray_to_line(angles, math.cos(heading),
                                                                         math.sin(heading), ahead))
        if far_wall:
            r = np.minimum(r, wall_scan(angles, 1.5, heading, 1))
        p = path_of(r, a0, inc, -1, 0.6, velocity=3.0)
        if ahead >= 1.6:
            assert p.valid, ahead  # a wall this far ahead leaves room to drive: not rejected
        if not far_wall and method_cfg.method == "walk":
            if p.valid:  # round the inside corner and on along the wall ahead, to the left
                assert p.xy[-1] @ np.array([-math.sin(heading), math.cos(heading)]) > 0.5, ahead
                seen += 1
            continue
        if not p.valid or not (math.isfinite(p.stop_s) and p.stop_s == pytest.approx(p.s[-1])):
            continue
        seen += 1
        # the rear axle's foot on the path (laser frame: the rear axle at (-lidar_x, 0))
        foot = np.argmin(np.hypot(p.xy[:, 0] + VEH.lidar_x, p.xy[:, 1]))
        s_car = p.s[foot]
        assert stop_speed(stopping, np.array([p.stop_s - s_car - VEH.front_overhang]))[0] >= MIN_PATH_SPEED - 0.02
    assert seen >= 3


def test_heading_into_the_other_wall_at_an_angle_the_path_starts_on_the_followed_wall():
    """A right-wall follower 0.28 m from the left wall and heading into it at 22 deg: the left wall crosses to
    the right half of the scan ahead, and its offsets there run back towards the car. The path must start on
    the right wall's offset and lead forward, not on those (it did: a 1 m path back to the car, a stall)."""
    a = -0.38  # the corridor's direction in the laser frame [rad]
    nx, ny = -math.sin(a), math.cos(a)  # its left normal
    angles, a0, inc = beam_angles(1081)
    c_left, c_right = 0.3 * ny, -2.5 * ny
    r = np.minimum(ray_to_line(angles, nx, ny, c_left), ray_to_line(angles, nx, ny, c_right))
    d = 0.6
    p = path_of(r, a0, inc, -1, d, velocity=2.0)
    assert p.valid
    assert p.xy[1, 0] > p.xy[0, 0]  # leads forward
    off = p.xy @ np.array([nx, ny])  # signed offset across the corridor
    assert np.all(np.abs(off - (c_right + d)) < 0.1)  # at d from the right wall all along
    assert p.s[-1] > 2.0


#: a loop corridor (outer and inner polygon, world frame [m]) and a start in it facing the outer wall, which it
#: follows on its right, at 70 deg to it; the inner wall runs 1.4 m behind the car, cut by the 270 deg field of view
LOOP_WALLS = [(-10.055, -3.548, 3.303, -10.315), (3.303, -10.315, 7.804, -1.429), (7.804, -1.429, 6.292, 3.187),
              (6.292, 3.187, -1.583, 7.176), (-1.583, 7.176, -5.227, 5.983), (-5.227, 5.983, -10.055, -3.548),
              (-6.22, -2.292, 2.047, -6.48), (2.047, -6.48, 4.725, -1.194), (4.725, -1.194, 3.949, 1.175),
              (3.949, 1.175, -1.818, 4.097), (-1.818, 4.097, -3.216, 3.639), (-3.216, 3.639, -6.22, -2.292)]
LOOP_START = (-0.948, -5.400, -1.692)  # rear axle x, y [m], heading [rad]


@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("edge", ["clean", "dropouts", "far_spike"])
def test_the_field_of_view_ends_no_wall_the_path_follows_the_wall_ahead_not_the_one_behind(edge, side, method_cfg):
    # where the scan stops (the LiDAR's field of view) the wall behind the car goes on unseen: no wall end to
    # round. Rounded there, its offsets curled forwards round the last beam's return, that run led "forward" and,
    # nearest to the car, became the path: the wall behind, followed backwards (a full turn on the suite's
    # corridor-0040, both controllers; the walk never took that run: for it a regression check). A beam or two
    # lost at the limit (a dropout, a return on the car's own body, one far spike) is no wall end either: fewer
    # beams than make a gap between two returns (UNKNOWN_GAP). side +1: the world mirrored (y -> -y), the wall
    # behind the car then at the scan's last return
    x, y, th = LOOP_START
    lx, ly = x + VEH.lidar_x * math.cos(th), y + VEH.lidar_x * math.sin(th)
    c, s = math.cos(th), math.sin(th)

    def to_laser(px, py):
        return (c * (px - lx) + s * (py - ly), -side * (-s * (px - lx) + c * (py - ly)))

    segs = [(*to_laser(x0, y0), *to_laser(x1, y1)) for x0, y0, x1, y1 in LOOP_WALLS]
    angles, a0, inc = beam_angles(1081)
    r = ray_to_segments(angles, segs)
    limit = slice(0, 2) if side < 0 else slice(-2, None)  # the beams at the limit behind the car, on its side
    if edge == "dropouts":
        r[limit] = np.nan
    elif edge == "far_spike":
        r[limit.start if side < 0 else -1] = 20.0
    p = path_of(r, a0, inc, side, 0.99)
    assert p.valid
    i = int(np.searchsorted(p.s, 1.0))
    heading = -side * math.atan2(*(p.xy[i] - p.xy[0])[::-1]) + th  # the path's first metre, world frame
    wall = math.atan2(-10.315 + 3.548, 3.303 + 10.055)  # the outer wall's direction (the route's)
    assert abs(math.remainder(heading - wall, 2.0 * math.pi)) < math.radians(15.0)
    x0, y0 = p.xy[0]
    assert x0 > 0.5  # it starts ahead, on the wall the car faces


@pytest.mark.parametrize("side", [-1, 1])
def test_a_return_with_no_returns_beyond_it_ends_its_wall_even_at_the_scans_own_end(side):
    # a box ahead in the lane, nothing else on the far side of the car: the box's far corner is the scan's first
    # (or last) return, and the beams beyond it see nothing. That is a wall end (rounded), not the field of
    # view's limit: the path goes round the box
    from tests.scans import box_segments, segments_scan

    angles, a0, inc = beam_angles(1081)
    segs = np.concatenate((np.array([[-5.0, side * 0.7, 40.0, side * 0.7]]), box_segments(2.7, -side * 0.1, 0.4)))
    r = segments_scan(angles, segs)
    scan = parse_scan(r, a0, inc, range_max=30.0)
    lo, hi = scan.beams_outside(float(scan.angles[0]), float(scan.angles[-1]))
    assert (lo > 100.0, hi > 100.0) == ((True, False) if side > 0 else (False, True))  # nothing beyond the box
    p = path_of(r, a0, inc, side, 0.7)
    assert p.valid
    # it bends round the box's near corner, away from the wall (cut there, not rounded, it stopped in front of the
    # box 0.27 m off the line), at d from the corner
    assert -side * p.xy[-1, 1] > 0.5
    corner = np.array([2.5, -side * 0.3])
    assert np.min(np.hypot(*(p.xy - corner).T)) > 0.7 - TOL - 0.01


# -- obstacles that are no wall (a person seen moving who stopped: safety.movers, Motion.standing) --------------------------------
def _person_scan(x_person, cross_wall=False, beside=None):
    """A wall 1 m to the right, the far wall 2.5 m to the left, a 0.4 m person on the path (d = 1) x_person [m]
    ahead of the LiDAR; cross_wall: a wall across the whole lane at the person's near face instead (no person);
    beside: (x, y) [m] of a person off the path as well. -> (scan, mask of the people's returns)."""
    angles, a0, inc = beam_angles(1081)
    segs = [(-10.0, -1.0, 20.0, -1.0), (-10.0, 2.5, 20.0, 2.5)]
    if cross_wall:
        segs.append((x_person - 0.2, -1.0, x_person - 0.2, 2.5))
    else:
        segs.extend(map(tuple, box_segments(x_person, 0.0, 0.4)))
    if beside is not None:
        segs.extend(map(tuple, box_segments(*beside, 0.4)))
    scan = parse_scan(ray_to_segments(angles, segs), a0, inc, range_max=30.0)
    person = (np.abs(scan.x - x_person) <= 0.21) & (np.abs(scan.y) <= 0.21) & (not cross_wall)
    if beside is not None:
        person |= (np.abs(scan.x - beside[0]) <= 0.21) & (np.abs(scan.y - beside[1]) <= 0.21)
    return scan, person


@pytest.mark.parametrize("method_cfg", ["offsets"], indirect=True)  # the walk ignores `obstacles`
def test_a_person_in_the_lane_is_no_wall_the_path_stops_before_them(method_cfg):
    scan, person = _person_scan(4.0)
    assert person.sum() > 5
    # as a wall: the path walks round them at d, on the side where they came from and will walk next
    wall = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0)
    assert wall.valid and np.max(wall.xy[:, 1]) > 0.8
    # as an obstacle: the path stays at d from the followed wall and stops before them
    p = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=person)
    assert p.valid
    assert np.max(np.abs(p.xy[:, 1])) <= TOL + 0.01
    assert p.xy[-1, 0] < 4.0 - 0.2 - (0.5 * VEH.width + method_cfg.body_margin)
    assert math.isfinite(p.stop_s) and p.v_max[-1] == 0.0
    # a mask that is not one per return, marks nothing, or only returns the path does not look at (beyond
    # max_range + 2 d) is no mask
    far = np.zeros_like(person)
    far[np.argmax(scan.ranges)] = True
    assert scan.ranges.max() > method_cfg.max_range + 2.0
    for bad in (person[:-1], np.zeros_like(person), person.astype(float), far):
        q = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=bad)
        assert np.array_equal(q.xy, wall.xy)


@pytest.mark.parametrize("method_cfg", ["offsets"], indirect=True)
def test_before_a_person_where_the_car_stands_the_path_is_one_to_wait_on(method_cfg):
    # the person 1.4 m ahead of the LiDAR (their near face 1.2 m): the path stops where the car stands (no speed
    # anywhere on it). A path of a wall's that leaves the car no speed is no path ("too_short": the seed's front
    # turn drives round what blocks it); before a person, who will move, it is a valid path to wait on
    scan, person = _person_scan(1.4)
    p = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=person)
    assert p.valid and np.all(p.v_max == 0.0) and math.isfinite(p.stop_s)
    assert p.xy[-1, 0] < 1.2 - (0.5 * VEH.width + method_cfg.body_margin)
    # the same person 0.2 m nearer: the path would be shorter than min_length: no path either way
    scan, person = _person_scan(1.2)
    assert reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=person).reason == "too_short"


@pytest.mark.parametrize("method_cfg", ["offsets"], indirect=True)
@pytest.mark.parametrize("beside", [(0.3, 1.1), (0.6, 1.2)])
def test_a_path_a_wall_across_the_lane_ends_is_no_wait_with_a_person_beside_it(method_cfg, beside):
    # a wall across the lane 1.2 m ahead, where the car stands: no path (the seed's front turn), also with a
    # person standing beside the lane (off the path, left of it): what ends the path is the wall, not them
    wall, marks = _person_scan(1.4, cross_wall=True, beside=beside)
    assert marks.sum() > 5
    assert reference_path(wall, -1, 1.0, VEH, method_cfg, velocity=3.0).reason == "too_short"
    p = reference_path(wall, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=marks)
    assert p.reason == "too_short" and not p.held


@pytest.mark.parametrize("method_cfg", ["offsets"], indirect=True)
def test_the_path_before_a_person_ends_within_d_of_them_and_is_held(method_cfg):
    # the stop before a person: no nearer than the clearance rule cuts the wall's offsets, no farther than d (+ one
    # sample); the path says it is held (a wait), and without the person marked it is not
    scan, person = _person_scan(3.0)
    p = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=person)
    gap = float(np.min(np.hypot(scan.x[person] - p.xy[-1, 0], scan.y[person] - p.xy[-1, 1])))
    body = 0.5 * VEH.width + method_cfg.body_margin
    assert p.held and body <= gap <= 1.0 + method_cfg.point_spacing
    assert not reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0).held
    # the mask is read per return in the scan's order, also where far returns (beyond max_range + 2 d, left out
    # by the path) come before the person's in it: the followed wall starting beside the car, a far wall beyond
    angles, a0, inc = beam_angles(1081)
    segs = [(-0.5, -1.0, 20.0, -1.0), (-10.0, 2.5, 20.0, 2.5), (-60.0, -30.0, 60.0, -30.0),
            *map(tuple, box_segments(3.0, 0.0, 0.4))]
    far = parse_scan(ray_to_segments(angles, segs), a0, inc, range_max=60.0)
    first = np.flatnonzero(far.ranges > method_cfg.max_range + 2.0)
    assert first.shape[0] > 20 and first[0] == 0
    marks = (np.abs(far.x - 3.0) <= 0.21) & (np.abs(far.y) <= 0.21)
    q = reference_path(far, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=marks)
    assert q.held and np.allclose(q.xy[-1], p.xy[-1], atol=0.05)


@pytest.mark.parametrize("method_cfg", ["offsets"], indirect=True)
def test_held_is_what_stands_in_the_way_nearest_ahead_of_the_end(method_cfg):
    # held: of the outline ahead of the path's end, within `body` across its line, the nearest is the person's
    angles, a0, inc = beam_angles(1081)
    lane = [(-10.0, -1.0, 20.0, -1.0), (-10.0, 2.5, 20.0, 2.5)]

    def path(boxes, marked):
        segs = lane + [tuple(sg) for b in boxes for sg in box_segments(*b, 0.4)]
        scan = parse_scan(ray_to_segments(angles, segs), a0, inc, range_max=30.0)
        mask = np.zeros(scan.x.shape[0], dtype=bool)
        for b in marked:
            mask |= (np.abs(scan.x - b[0]) <= 0.21) & (np.abs(scan.y - b[1]) <= 0.21)
        return reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=mask)

    # a person a little off the path's line (their near side on it) is in the way
    p = path([(3.0, 0.2)], [(3.0, 0.2)])
    assert p.valid and p.held
    # an unmarked box in the lane before the marked person ends the path: a stop, not a wait
    q = path([(2.2, 0.0), (3.4, 0.0)], [(3.4, 0.0)])
    assert q.valid and math.isfinite(q.stop_s) and not q.held
    # a marked person far beyond the reliable range: the path is no stop there, so no wait either
    r = path([(6.5, 0.0)], [(6.5, 0.0)])
    assert r.valid and not math.isfinite(r.stop_s) and not r.held


@pytest.mark.parametrize("method_cfg", ["walk"], indirect=True)
def test_the_walk_follows_an_obstacle_like_a_wall(method_cfg):
    scan, person = _person_scan(4.0)
    a = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0)
    b = reference_path(scan, -1, 1.0, VEH, method_cfg, velocity=3.0, obstacles=person)
    assert np.array_equal(a.xy, b.xy)
