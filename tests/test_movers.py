"""Moving objects (mpc_wall.safety.movers): what moves gets its velocity, what stands never does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall.models import mit_racecar
from mpc_wall.safety.movers import (
    BASELINE,
    COAST_TIME,
    MAX_GAP,
    MOVER_MEMORY,
    MOVER_SCANS,
    STAND_AFTER,
    Motion,
    MovingObjects,
    clusters,
)
from mpc_wall.safety.rear import arc_motion
from tests.scans import beam_angles, box_segments, segments_scan

VEH = mit_racecar()
PERIOD = 0.025  # [s] a 40 Hz LiDAR
WALL = np.array([[-5.0, 1.0, 40.0, 1.0]])  # a long wall on the left


def drive(segments_at, speed: float, curvature: float, duration: float, n_beams: int = 1081,
          noise: float = 0.01, seed: int = 0, period: float = PERIOD, told=None):
    """Drive the car at `speed` [m/s] on an arc of `curvature` [1/m] from the origin for `duration` [s] through a
    world of segments_at(t) -> (S, 4); yield (t, pose, x, y, motion) per scan (rear-axle frame points, the
    tracker's answer). The dead reckoning the tracker is given is the exact motion, or told = (speed,
    curvature): what it is told instead (wheels that lag the command, a wheel that slips)."""
    rng = np.random.default_rng(seed)
    angles, _, _ = beam_angles(n_beams)
    fov = (float(angles[0]), float(angles[-1]))
    tracker = MovingObjects()
    pose = np.zeros(3)
    t = 0.0
    ds = 0.0
    while t <= duration + 1e-9:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        lidar = (pose[0] + c * VEH.lidar_x, pose[1] + s * VEH.lidar_x, pose[2])
        r = segments_scan(angles, segments_at(t), lidar)
        r = r + rng.normal(0.0, noise, r.shape)
        ok = np.isfinite(r) & (r > 0.05)
        a, rr = angles[ok], r[ok]
        x, y = rr * np.cos(a) + VEH.lidar_x, rr * np.sin(a)
        if told is None or t == 0.0:
            motion = tracker.update(t, ds, curvature, x, y, rr, a, fov)
        else:
            motion = tracker.update(t, told[0] * period, told[1], x, y, rr, a, fov)
        yield t, pose.copy(), x, y, motion
        ds = speed * period
        dx, dy, dpsi = arc_motion(ds, curvature)
        pose = np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dpsi])
        t += period


def _world_xy(pose, x, y):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[0] + c * x - s * y, pose[1] + s * x + c * y


STILL = np.concatenate((np.array([[-5.0, 1.2, 40.0, 1.2]]), box_segments(3.0, -0.9, 0.4),
                        box_segments(2.0, 0.8, 0.3), box_segments(6.0, -0.7, 0.5),
                        np.array([[6.0, -3.0, 6.5, -1.5], [4.0, 0.6, 4.6, 0.7]])))


def _clear_of(segments, pose, margin):
    """Whether the LiDAR at pose is at least margin [m] from every segment (the scene is drivable)."""
    p = np.array([pose[0] + math.cos(pose[2]) * VEH.lidar_x, pose[1] + math.sin(pose[2]) * VEH.lidar_x])
    a, b = segments[:, :2], segments[:, 2:]
    e = b - a
    u = np.clip(np.einsum("ij,ij->i", p - a, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
    return bool(np.min(np.linalg.norm(a + u[:, None] * e - p, axis=1)) >= margin)


@pytest.mark.parametrize("n_beams", [1081, 100])
@pytest.mark.parametrize("speed,curvature", [(2.0, 0.0), (3.5, 0.0), (1.5, 0.12), (1.5, -0.05), (0.0, 0.0)])
def test_nothing_that_stands_moves(n_beams, speed, curvature):
    # a wall and boxes (people standing, a chair, a panel) that the car drives past: other faces come into
    # view, occlusion edges slide along what is behind them; none of it is motion (in this noise draw; over other
    # draws and with dropouts a 100-beam LiDAR gives a standing object a velocity on ~0.1-0.5 % of scans)
    flagged = 0
    for _, pose, _, _, motion in drive(lambda t: STILL, speed, curvature, 2.0, n_beams=n_beams):
        assert _clear_of(STILL, pose, 0.3)
        flagged += int(motion.moving.sum()) + motion.ghost_x.shape[0]  # nor is anything predicted on
        flagged += int(motion.movers.sum())  # nor taken for a person who stopped (step 6)
    assert flagged == 0


@pytest.mark.parametrize("n_beams", [1081, 100])
@pytest.mark.parametrize("told", [(2.0, 0.4), (2.0, -0.4), (2.0, 0.15), (2.0, -0.8)])
def test_a_wrong_dead_reckoning_does_not_make_the_world_move(n_beams, told):
    # the car drives straight at 2 m/s; it is told it turns at 0.15-0.8 1/m (the wheels' angle lags the command
    # by 0.05-0.25 rad, or the tyres slip): registered on the scan, the car's turn is the true one and nothing
    # that stands moves (on dead reckoning alone a box 3 m away would seem to move at 2.4 m/s at 0.4 1/m)
    flagged = 0
    for _, _, _, _, motion in drive(lambda t: STILL, 2.0, 0.0, 2.0, n_beams=n_beams, told=told):
        flagged += int(motion.moving.sum())
    assert flagged == 0


def test_the_registered_motion_is_the_true_one():
    tr = MovingObjects()
    angles, _, _ = beam_angles(1081)
    poses = [np.zeros(3), np.array([0.05, 0.004, 0.03])]  # the true motion between the two scans
    for k, pose in enumerate(poses):
        r = segments_scan(angles, STILL, (pose[0] + math.cos(pose[2]) * VEH.lidar_x,
                                          pose[1] + math.sin(pose[2]) * VEH.lidar_x, pose[2]))
        ok = np.isfinite(r)
        x, y = r[ok] * np.cos(angles[ok]) + VEH.lidar_x, r[ok] * np.sin(angles[ok])
        tr.update(PERIOD * k, 0.05, 0.0 if k == 0 else -0.3, x, y, r[ok], angles[ok])  # told: a right turn
    np.testing.assert_allclose(tr._pose, poses[1], atol=2e-3)


@pytest.mark.parametrize("n_beams", [1081, 100])
@pytest.mark.parametrize("car_speed", [0.0, 1.0, 2.5])
@pytest.mark.parametrize("u", [(0.0, 1.0), (-1.2, 0.0), (0.7, -0.7)])
def test_a_walking_person_gets_its_velocity(n_beams, car_speed, u):
    # a 0.4 m box walking at u [m/s] (world frame) from 2.5 m ahead (+ 0.5 s of the car's travel), 1 m to the right;
    # the car drives straight along x, so its frame is the world's translated
    start = np.array([2.5 + car_speed * 0.5, -1.0])

    def world(t):
        c = start + np.asarray(u) * t
        return np.concatenate((WALL, box_segments(c[0], c[1], 0.4)))

    share, errors = [], []
    for t, pose, x, y, motion in drive(world, car_speed, 0.0, 1.0, n_beams=n_beams):
        wx, wy = _world_xy(pose, x, y)
        on_box = np.hypot(wx - (start[0] + u[0] * t), wy - (start[1] + u[1] * t)) < 0.35
        assert not motion.moving[~on_box].any()  # the wall never moves
        if t >= BASELINE + 0.1 and on_box.any():
            share.append(motion.moving[on_box].mean())
            k = on_box & motion.moving
            if k.any():
                errors.append(np.linalg.norm(np.array([motion.vx[k].mean(), motion.vy[k].mean()]) - np.asarray(u)))
    # most of its returns are flagged (a face seen edge-on breaks into single returns: those are not; with 100
    # beams a shift below the beam spacing at its range is not believed), the velocity within 0.1 m/s on average
    # with the Hokuyo's 1081 beams, 0.25 m/s with 100 beams
    hokuyo = n_beams > 1000
    assert len(share) > 20 and np.mean(share) >= (0.75 if hokuyo else 0.6)
    assert np.mean(errors) <= (0.1 if hokuyo else 0.25) and np.max(errors) <= (0.5 if hokuyo else 0.6)


def test_velocities_are_in_the_current_rear_axle_frame():
    # the car turns: the same world velocity reads differently in its rotated frame
    start = np.array([3.0, -1.5])
    u = np.array([0.0, 1.0])

    def world(t):
        c = start + u * t
        return np.concatenate((WALL, box_segments(c[0], c[1], 0.4)))

    checked = 0
    for t, pose, x, y, motion in drive(world, 1.5, 0.6, 1.0):
        wx, wy = _world_xy(pose, x, y)
        on_box = np.hypot(wx - (start[0] + u[0] * t), wy - (start[1] + u[1] * t)) < 0.35
        if t >= BASELINE + 0.1 and motion.moving[on_box].any():
            c, s = math.cos(pose[2]), math.sin(pose[2])
            expect = np.array([c * u[0] + s * u[1], -s * u[0] + c * u[1]])
            v = np.array([motion.vx[on_box].mean(), motion.vy[on_box].mean()])
            assert np.linalg.norm(v - expect) <= 0.3
            checked += 1
    assert checked > 10


def test_a_gap_in_the_scans_starts_again():
    tr = MovingObjects()
    angles, _, _ = beam_angles(1081)

    def scan(t):
        r = segments_scan(angles, np.concatenate((WALL, box_segments(2.5, -1.0 + t, 0.4))),
                          (VEH.lidar_x, 0.0, 0.0))
        ok = np.isfinite(r)
        return r[ok] * np.cos(angles[ok]) + VEH.lidar_x, r[ok] * np.sin(angles[ok]), r[ok], angles[ok]

    t = 0.0
    while t < 0.5:
        m = tr.update(t, 0.0, 0.0, *scan(t), fov=(angles[0], angles[-1]))
        t += PERIOD
    assert m.any
    t += MAX_GAP + 0.1
    assert not tr.update(t, 0.0, 0.0, *scan(t), fov=(angles[0], angles[-1])).any  # no evidence across the gap
    assert tr.tracks >= 1


def _walking_tracker(n_scans: int = 16):
    """A tracker that has seen a box walk towards the car at 1 m/s for n_scans scans -> (tracker, next stamp,
    the scan function)."""
    tr = MovingObjects()
    angles, _, inc = beam_angles(1081)

    def scan(t):
        r = segments_scan(angles, np.concatenate((WALL, box_segments(2.5 - t, -0.6, 0.4))), (VEH.lidar_x, 0.0, 0.0))
        ok = np.isfinite(r)
        return r[ok] * np.cos(angles[ok]) + VEH.lidar_x, r[ok] * np.sin(angles[ok]), r[ok], angles[ok]

    m = None
    for k in range(n_scans):
        m = tr.update(PERIOD * k, 0.0, 0.0, *scan(PERIOD * k), fov=(angles[0], angles[-1]), increment=inc)
    assert m.any  # the box walks
    return tr, PERIOD * n_scans, scan


@pytest.mark.parametrize("bad", [
    dict(stamp=math.nan), dict(stamp="x"), dict(stamp=None), dict(ds=math.inf), dict(ds=5.0), dict(ds="1"),
    dict(curvature=math.nan), dict(x=np.array([1.0, math.nan, 1.0])), dict(y=np.zeros(2)), dict(x="abc"),
    dict(stamp=0.0),  # a stamp that does not advance
    dict(stamp=10.0),  # a gap longer than MAX_GAP
])
def test_bad_input_is_static_and_starts_again(bad):
    tr, t, scan = _walking_tracker()
    angles, _, _ = beam_angles(1081)
    fov = (angles[0], angles[-1])
    x, y, r, a = scan(t)
    twin, _, _ = _walking_tracker()
    assert twin.update(t, 0.0, 0.0, x, y, r, a, fov).any  # the same scan, good: the box walks
    args = dict(stamp=t, ds=0.0, curvature=0.0, x=x, y=y, ranges=r, angles=a, fov=fov)
    args.update(bad)
    m = tr.update(**args)
    assert isinstance(m, Motion) and not m.any
    assert np.all(m.vx == 0.0) and np.all(m.vy == 0.0)
    assert tr.tracks <= 1  # started again: at most this scan's own new track
    # and the next good scans are judged afresh: no velocity before a baseline of them has passed
    t2 = (args["stamp"] if isinstance(args["stamp"], float) and math.isfinite(args["stamp"]) else t) + PERIOD
    assert not tr.update(t2, 0.0, 0.0, *scan(t2), fov=fov).any
    assert twin.update(t + PERIOD, 0.0, 0.0, *scan(t + PERIOD), fov=fov).any  # (the one that went on: it walks)


def test_a_scan_without_returns_starts_again():
    tr, t, scan = _walking_tracker()
    angles, _, _ = beam_angles(1081)
    m = tr.update(t, 0.0, 0.0, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), (angles[0], angles[-1]))
    assert m.vx.shape == (0,) and tr.tracks == 0  # the car's motion across it is not seen
    assert not tr.update(t + PERIOD, 0.0, 0.0, *scan(t + PERIOD), fov=(angles[0], angles[-1])).any


def test_numpy_scalars_are_numbers():
    tr, t, scan = _walking_tracker()
    angles, _, _ = beam_angles(1081)
    m = tr.update(np.float32(t), np.float64(0.0), np.int64(0), *scan(t), fov=(np.float32(angles[0]), angles[-1]),
                  increment=np.float32(0.0043))
    assert m.any


@pytest.mark.parametrize("fov", [5.0, (), ("a", "b"), (math.nan, 1.0), None])
def test_an_odd_field_of_view_is_the_returns_own_extent(fov):
    # the box is the rightmost return of this scene: with the returns' own extent as the field of view its end
    # there is the field of view's edge, so it is not an object (in doubt, no velocity); nothing raises
    tr, t, scan = _walking_tracker()
    x, y, r, a = scan(t)
    m = tr.update(t, 0.0, 0.0, x, y, r, a, fov=fov)
    assert isinstance(m, Motion) and m.vx.shape == x.shape and not m.moving.any()


def test_an_object_in_noise_free_scans_stands_still_too():
    # the simulator's 100-beam LiDAR has no noise: a standing panel's returns lie exactly on its old surface, and
    # its centroid drifts along it as the beams sample other spots; none of it is motion
    rng = np.random.default_rng(1)
    flagged = 0
    for _ in range(20):
        cx, cy = rng.uniform(2.0, 6.0), rng.uniform(-2.5, -0.5)
        half, a = 0.5 * rng.uniform(0.3, 0.95), rng.uniform(0.0, math.pi)
        panel = np.array([[cx - half * math.cos(a), cy - half * math.sin(a), cx + half * math.cos(a),
                           cy + half * math.sin(a)]])
        world = np.concatenate((WALL, panel))
        for n_beams in (1081, 100):
            for speed, curvature in ((2.0, 0.0), (1.5, 0.2)):
                for _, _, _, _, motion in drive(lambda t, w=world: w, speed, curvature, 1.5, n_beams=n_beams,
                                                noise=0.0):
                    flagged += int(motion.any)
    assert flagged == 0


def test_clusters_link_neighbours_and_cut_at_jumps():
    a = np.radians(np.arange(10) * 0.25)
    r = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0])
    x, y = r * np.cos(a), r * np.sin(a)
    assert [c.tolist() for c in clusters(x, y, r, a)] == [[0, 1, 2], [3, 4, 5, 6], [7, 8, 9]]
    assert clusters(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)) == []


def _walk_then(stop_at: float, u=(0.0, 1.0), start=(2.0, -1.0)):
    """A 0.4 m box walking at u [m/s] from `start` until `stop_at` [s], then standing: the world of drive()."""
    def world(t):
        k = min(t, stop_at)
        return np.concatenate((WALL, box_segments(start[0] + u[0] * k, start[1] + u[1] * k, 0.4)))
    return world


def test_a_walker_who_stops_in_view_is_not_predicted_on():
    # walking at 1 m/s, then standing: their prediction walks on into free space, where the beams see the wall
    # beyond it; dropped within a few scans (step 5), and nothing moves afterwards
    ghosts_after = []
    for t, _, _, _, motion in drive(_walk_then(0.6), 0.0, 0.0, 1.6):
        if t > 0.6:
            ghosts_after.append((t, motion.ghost_x.shape[0] > 0))
    predicted = [t for t, g in ghosts_after if g]
    # the velocity over the baseline (0.2 s) still shows motion for ~0.2 s after they stop; then the prediction
    # walks across the beams of their own face (seen there, not through) until most of it is beyond the box
    assert predicted and max(predicted) <= 0.6 + 0.5, predicted
    assert not any(g for t, g in ghosts_after if t > 1.1)


def test_a_walker_who_leaves_the_field_of_view_is_predicted_on_then_forgotten():
    # walking backwards past the car on its left (world x decreasing): out of a 270 deg field of view behind the
    # LiDAR they are predicted on at their velocity for COAST_TIME, then forgotten
    left_at, seen_ghost, last_ghost = None, [], None
    u = (-1.0, 0.0)
    for t, _, _, _, motion in drive(_walk_then(10.0, u=u, start=(1.5, 0.6)), 0.0, 0.0, 3.5):
        cx = 1.5 + u[0] * t
        if left_at is None and math.atan2(0.6, cx - VEH.lidar_x) > 0.75 * math.pi + 0.3:
            left_at = t  # the whole box is behind the field of view's edge
        if motion.ghost_x.shape[0]:
            last_ghost = t
            if left_at is not None:
                # the prediction is where the box is (within its half size and the velocity's error)
                seen_ghost.append(abs(float(np.mean(motion.ghost_x)) - cx) <= 0.35)
    assert left_at is not None and seen_ghost and np.mean(seen_ghost) >= 0.9
    assert last_ghost is not None and last_ghost <= left_at + COAST_TIME


@pytest.mark.parametrize("with_beams", [True, False])
def test_in_open_space_the_beams_without_a_return_see_through_a_prediction(with_beams):
    # a walker stops in open space (nothing behind them): only the beams without a return can tell that the
    # prediction walking on is not there; given the whole scan they do, within ~0.5 s, else it lasts COAST_TIME
    tr = MovingObjects()
    angles, _, inc = beam_angles(1081)
    fov = (float(angles[0]), float(angles[-1]))
    last = None
    t = 0.0
    while t <= 1.8:
        k = min(t, 0.6)
        r = segments_scan(angles, box_segments(2.0, -1.0 + 1.0 * k, 0.4), (VEH.lidar_x, 0.0, 0.0))
        ok = np.isfinite(r)
        m = tr.update(t, 0.0, 0.0, r[ok] * np.cos(angles[ok]) + VEH.lidar_x, r[ok] * np.sin(angles[ok]), r[ok],
                      angles[ok], fov, increment=inc, beams=(angles, r) if with_beams else None)
        if m.ghost_x.shape[0]:
            last = t
        t += PERIOD
    assert last is not None  # it was predicted on for a while
    if with_beams:
        assert last <= 0.6 + 0.5
    else:
        assert last > 0.6 + COAST_TIME - 0.3  # (no evidence: the prediction runs its time)


def _box_returns(x, y, cx, cy, half=0.25):
    """Which of the rear-axle frame returns (x, y) lie on a box around (cx, cy) (world = rear-axle frame at rest)."""
    return (np.abs(x - cx) <= half) & (np.abs(y - cy) <= half)


def test_a_walker_who_stops_stays_a_mover_while_tracked_and_a_box_never_is():
    # step 6: a person walks in at 1 m/s, stops 0.6 s later and stands for a second (the car at rest): once seen
    # moving, their returns stay `movers` while they stand (no velocity, not `moving`); the standing boxes of STILL
    # beside them never are
    def world(t):
        k = min(t, 0.6)
        return np.concatenate((WALL, box_segments(2.0, -1.0 + 1.0 * k, 0.4), box_segments(4.0, -0.9, 0.4)))

    standing = []
    for t, _, x, y, motion in drive(world, 0.0, 0.0, 1.6):
        person = _box_returns(x, y, 2.0, -1.0 + min(t, 0.6))
        box = _box_returns(x, y, 4.0, -0.9)
        assert not motion.movers[box].any()
        assert motion.movers.shape == x.shape and motion.movers.dtype == bool
        if t > 1.0:
            standing.append((bool(motion.movers[person].all()), bool(motion.moving[person].any()),
                             bool(motion.standing[person].all())))
        assert not (motion.standing & motion.moving).any()
    assert standing and all(m for m, _, _ in standing), standing  # a mover, standing ...
    assert not any(mv for _, mv, _ in standing)  # ... not moving
    assert all(s for _, _, s in standing)


def test_a_mover_mark_goes_with_its_track():
    # the walker stops, then is hidden for 0.4 s (longer than TRACK_TIMEOUT: the track is dropped) and seen again
    # where they stand: a new track, never seen moving, has no mark. A Motion built without marks reads its moving
    # returns as the movers
    def world(t):
        k = min(t, 0.6)
        person = box_segments(2.0, -1.0 + 1.0 * k, 0.4) if not 1.0 <= t < 1.4 else np.zeros((0, 4))
        return np.concatenate((WALL, person))

    seen = {}
    for t, _, x, y, motion in drive(world, 0.0, 0.0, 1.8):
        person = _box_returns(x, y, 2.0, -0.4)
        if person.any():
            seen[round(t, 3)] = bool(motion.movers[person].all())
    assert seen and all(v for t, v in seen.items() if 0.8 < t < 1.0)
    assert not any(v for t, v in seen.items() if t >= 1.4)
    m = Motion(np.zeros(3), np.zeros(3), np.array([True, False, True]))
    assert m.movers.tolist() == [True, False, True] and not m.standing.any()
    m = Motion(np.zeros(5), np.zeros(5), np.array([True, False, False, False, False]),
               stood=np.array([0.0, 1.0, 0.05, math.inf, MOVER_MEMORY + 0.5]))
    assert m.movers.tolist() == [True, True, True, False, False]
    assert m.standing.tolist() == [False, True, False, False, False]  # (0.05 s: a walker's velocity failing)
    assert not Motion.still(4).movers.any()


def test_a_person_who_stands_for_longer_than_the_memory_is_part_of_the_scene_again():
    # step 6's bound: seen moving until 0.6 s, then standing; a mover until MOVER_MEMORY after their last motion
    # (standing from STAND_AFTER on), then not (the car waits for a standing person at most that long)
    marks = []
    for t, _, x, y, motion in drive(_walk_then(0.6), 0.0, 0.0, MOVER_MEMORY + 1.5, n_beams=541):
        person = _box_returns(x, y, 2.0, -0.4)
        if t > 0.9 and person.any():
            # (most of their returns: a grazing one on a side face may fall into no candidate cluster)
            marks.append((t, float(motion.standing[person].mean()) > 0.5, bool(motion.movers[person].any()),
                          bool(motion.standing[person].any())))
    last_moving = 0.6 + BASELINE  # (the velocity over the baseline shows motion a little longer)
    assert all(s for t, s, _, _ in marks if last_moving + STAND_AFTER < t < 0.6 + MOVER_MEMORY - 0.1)
    assert not any(m or s for t, _, m, s in marks if t > last_moving + MOVER_MEMORY + 0.1)


@pytest.mark.parametrize(("streak", "mover"), [(1, False), (MOVER_SCANS - 1, False), (MOVER_SCANS, True)])
def test_a_mover_is_seen_moving_on_several_scans_in_a_row(streak, mover, monkeypatch):
    # step 6: a velocity believed on fewer than MOVER_SCANS scans in a row (a false one on something that stands:
    # a few scans in a thousand with a 100-beam LiDAR) makes no mover; on MOVER_SCANS it does, and the object stays
    # one while it stands. Step 4 is replaced by one that believes a velocity on `streak` scans from t = 0.5 s
    from mpc_wall.safety import movers as movers_module

    calls = {"t": []}

    def fake(self, tr, X, Y, sampled):
        t = tr.last[0]
        calls["t"].append(t)
        k = round((t - 0.5) / PERIOD)
        return (0.5, 0.0) if 0 <= k < streak else None

    monkeypatch.setattr(movers_module.MovingObjects, "_velocity", fake)
    still = np.concatenate((WALL, box_segments(2.0, -0.6, 0.4)))
    marked = []
    for t, _, x, y, motion in drive(lambda t: still, 0.0, 0.0, 1.2):
        box = _box_returns(x, y, 2.0, -0.6)
        if t > 0.5 + MOVER_SCANS * PERIOD + STAND_AFTER:
            marked.append(bool(motion.standing[box].any()))
    assert calls["t"]  # (the tracker asked for velocities)
    assert marked and all(m == mover for m in marked), marked
