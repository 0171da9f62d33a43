"""The safety monitor and moving objects (safety.monitor, "Moving objects"): it stops while braking still brings the
car to rest before a person walking towards it could meet it; it does not stop for people who pass by."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mpc_wall.models import VehicleParams
from mpc_wall.safety import SafetyConfig, SafetyMonitor
from mpc_wall.safety import movers as movers_module
from mpc_wall.safety.monitor import REST_SPEED, mover_contact
from tests.scans import beam_angles, box_segments, segments_scan

CAR = VehicleParams()
CFG = SafetyConfig()
BODY_HALF = 0.5 * CAR.width
BODY_MID = 0.5 * (CAR.front_overhang - CAR.rear_overhang)  # the body's centre ahead of the rear axle [m]
BODY_HALF_LEN = 0.5 * (CAR.front_overhang + CAR.rear_overhang)
PERSON = 0.4  # [m] a person as a square box
WALL_RIGHT = np.array([[-10.0, -1.2, 60.0, -1.2]])


def drive(person_at, speed: float, duration: float, *, period: float = 0.025, config: SafetyConfig = CFG,
          n_beams: int = 1081, noise: float = 0.005, seed: int = 0, descending: bool = False, states: bool = False):
    """The car drives straight along +x from the origin at `speed` [m/s] beside a wall, the monitor judging every
    scan (period [s]); on a stop it keeps its speed for the stopping model's reaction time, then brakes at its
    brake_decel (the model the monitor assumes); released, it accelerates back at max_accel. The person is a box
    at person_at(t) -> (cx, cy) [m] (world frame). -> dict: reasons (the verdicts' reasons in order), first_stop
    (time [s] and reason of the first stop, or None), contact_speed (the car's speed [m/s] at the first contact,
    None: none), x (where the car ended [m]), states (the monitor's state after each scan, with states=True).
    descending: the beams in clockwise order (a negative angle increment)."""
    rng = np.random.default_rng(seed)
    angles = beam_angles(n_beams)[0]
    mon = SafetyMonitor(CAR, config)
    st = config.stopping
    x, v, t = 0.0, speed, 0.0
    stop_since = None
    out = dict(reasons=[], first_stop=None, contact_speed=None, states=[])
    while t <= duration + 1e-9:
        cx, cy = person_at(t)
        # contact: the two axis-aligned boxes overlap
        gap_x = abs(cx - (x + BODY_MID)) - (BODY_HALF_LEN + 0.5 * PERSON)
        gap_y = abs(cy) - (BODY_HALF + 0.5 * PERSON)
        if gap_x <= 0.0 and gap_y <= 0.0:
            out["contact_speed"] = v
            break
        segs = np.concatenate((WALL_RIGHT, box_segments(cx, cy, PERSON)))
        r = segments_scan(angles, segs, (x + CAR.lidar_x, 0.0, 0.0))
        r = r + rng.normal(0.0, noise, r.shape)
        if descending:  # the same beams, clockwise
            verdict = mon.check(r[::-1].copy(), angles[::-1].copy(), v, t, steering=0.0, command_speed=speed)
        else:
            verdict = mon.check(r, angles, v, t, steering=0.0, command_speed=speed)
        out["reasons"].append(verdict.reason)
        if states:
            out["states"].append(mon.state)
        if verdict.stop:
            if out["first_stop"] is None:
                out["first_stop"] = (t, verdict.reason)
            stop_since = t if stop_since is None else stop_since
        else:
            stop_since = None
        for _ in range(5):  # the car's motion over the period, in 5 steps
            h = period / 5.0
            if stop_since is not None and t - stop_since >= st.reaction_time - 1e-9:
                v = max(0.0, v - st.brake_decel * h)
            elif stop_since is None:
                v = min(speed, v + CAR.max_accel * h)
            x += v * h
            t += h
    out["x"] = x
    return out


def _flank(speed: float, walk: float = 1.0, start_y: float = 1.6):
    """A person walking at `walk` [m/s] straight at the car's left flank: without a stop they would meet its
    middle, the car going on at `speed` [m/s]."""
    meet_y = BODY_HALF + 0.5 * PERSON
    t_meet = (start_y - meet_y) / walk
    x_meet = speed * t_meet + BODY_MID
    return lambda t: (x_meet, start_y - walk * t)


@pytest.mark.parametrize("speed", [0.8, 1.5, 2.5])
def test_a_person_walking_into_the_flank_finds_the_car_at_rest(speed):
    run = drive(_flank(speed), speed, 3.0)
    assert run["first_stop"] is not None and run["first_stop"][1] == "mover", run["first_stop"]
    assert run["contact_speed"] is None or run["contact_speed"] <= 0.05, run["contact_speed"]
    # without predicting them the side zone sees them 5 cm from the body: the car hits them at speed
    blind = drive(_flank(speed), speed, 3.0, config=replace(CFG, predict_movers=False))
    assert blind["contact_speed"] is not None and blind["contact_speed"] >= 0.5 * speed, blind["contact_speed"]


@pytest.mark.parametrize(("speed", "start_y"), [(1.0, 2.5), (1.5, 2.5), (2.5, 3.0)])
def test_a_5_hz_lidar_stops_a_scan_earlier(speed, start_y):
    # a stop decided on the next scan comes one period (0.2 s) later: the test drives that period on first (the
    # lead; without it each of these cases meets the person at 0.08-0.6 m/s)
    run = drive(_flank(speed, start_y=start_y), speed, 4.0, period=0.2)
    assert run["first_stop"] is not None and run["first_stop"][1] == "mover"
    assert run["contact_speed"] is None or run["contact_speed"] <= 0.05, run["contact_speed"]


@pytest.mark.parametrize("path", ["passes_by", "walks_away", "walks_along"])
def test_people_who_do_not_meet_the_car_do_not_stop_it(path):
    speed = 2.0
    person = {
        "passes_by": lambda t: (6.0 - 1.2 * t, 0.9),          # towards the car, 0.9 m to its left
        "walks_away": lambda t: (3.0 + 0.3 * t, 0.7 + 1.0 * t),  # from beside its path outwards
        "walks_along": lambda t: (1.0 + 1.2 * t, 0.75),       # beside it, slower than the car
    }[path]
    run = drive(person, speed, 3.0)
    assert run["contact_speed"] is None
    assert "mover" not in run["reasons"] and run["first_stop"] is None, run["first_stop"]


def test_a_person_crossing_where_going_on_would_just_miss_them_is_not_left_to_chance():
    # they cross at 1.5 m/s where the car going on at 2 m/s would pass a few cm ahead of them; the stop comes while
    # braking still ends at rest (a rule that let the car go on while going on missed them stopped one scan too
    # late here and met them at 0.58 m/s)
    run = drive(lambda t: (2.85, 2.8 - 1.5 * t), 2.0, 3.0)
    assert run["first_stop"] is not None and run["first_stop"][1] == "mover"
    assert run["contact_speed"] is None or run["contact_speed"] <= 0.05, run["contact_speed"]


def test_descending_beam_angles_give_the_same_stop():
    # a driver that scans clockwise (negative angle_increment): the monitor sorts the returns for the tracker
    up = drive(_flank(1.5), 1.5, 3.0)
    down = drive(_flank(1.5), 1.5, 3.0, descending=True)
    assert down["first_stop"] == up["first_stop"] and down["contact_speed"] == up["contact_speed"]


def test_the_car_stays_stopped_while_a_slow_walker_is_on_its_course():
    # a person crossing 5 m ahead at 0.5 m/s: the car stops for them (a mover stop, not beside the body:
    # stopped-front) and stays stopped until they have crossed; it is not let go while they are on its course
    run = drive(lambda t: (5.0, 1.6 - 0.5 * t), 2.0, 8.0, states=True)
    assert run["first_stop"] is not None and run["first_stop"][1] == "mover"
    t_stop = run["first_stop"][0]
    assert run["states"][round(t_stop / 0.025)] == "stopped-front"
    crossed = (1.6 + BODY_HALF + 0.5 * PERSON + CFG.lateral_margin) / 0.5  # [s] their far edge past the body's side
    between = [r for k, r in enumerate(run["reasons"]) if t_stop < 0.025 * k < crossed - 0.3]
    assert between and "clear" not in between
    assert run["contact_speed"] is None and run["x"] > 6.0  # then it drove on


def test_a_person_crossing_ahead_stops_the_car_and_it_drives_on_once_they_passed():
    speed = 2.0
    # crossing the car's path 3.2 m ahead of its start at 1.2 m/s from the left, gone past the right edge by 1.5 s
    run = drive(lambda t: (3.2, 1.5 - 1.2 * t), speed, 5.0)
    assert run["contact_speed"] is None
    assert run["first_stop"] is not None and run["first_stop"][1] == "mover"
    assert run["reasons"][-1] == "clear" and run["x"] > 5.0  # released: the car drove on past the crossing


def test_a_person_walking_in_from_behind_the_field_of_view_is_predicted_on():
    # a person behind-left, walking after the car and towards its rear corner: a 270 deg LiDAR loses them ~0.3 m
    # before they reach it; predicted on (safety.movers step 5), the car stops first and stands when they arrive
    speed, walk_x, walk_y = 0.8, 0.8, -0.8
    meet_y = BODY_HALF + 0.5 * PERSON
    start_y = meet_y + 1.2
    t_meet = (start_y - meet_y) / -walk_y
    x_meet = speed * t_meet - CAR.rear_overhang  # at the rear corner then
    x0 = x_meet - walk_x * t_meet

    def person(t):
        return x0 + walk_x * t, start_y + walk_y * t

    run = drive(person, speed, 3.0)
    assert run["first_stop"] is not None and run["first_stop"][1] == "mover"
    assert run["contact_speed"] is None or run["contact_speed"] <= 0.05, run["contact_speed"]


def test_without_the_prediction_out_of_sight_the_rear_corner_is_hit(monkeypatch):
    # the same walk with step 5 off (COAST_TIME 0): once out of sight nothing stops the car
    monkeypatch.setattr(movers_module, "COAST_TIME", 0.0)
    speed, walk_x, walk_y = 0.8, 0.8, -0.8
    meet_y = BODY_HALF + 0.5 * PERSON
    start_y = meet_y + 1.2
    t_meet = (start_y - meet_y) / -walk_y
    x0 = speed * t_meet - CAR.rear_overhang - walk_x * t_meet
    run = drive(lambda t: (x0 + walk_x * t, start_y + walk_y * t), speed, 3.0)
    assert run["contact_speed"] is not None and run["contact_speed"] > 0.05


def test_mover_contact_geometry():
    # a point 0.5 m left of the body's middle walking in at 1 m/s meets the car going on at 1 m/s ...
    x0 = BODY_MID + 1.0 * 0.3
    t = mover_contact([x0], [BODY_HALF + 0.5], [0.0], [-1.0], 1.0, 0.0, 0.0, CAR, CFG)
    assert math.isfinite(t) and 0.2 <= t <= 0.6
    # ... walking out, or standing, it does not; at rest nothing is predicted
    assert math.isinf(mover_contact([x0], [BODY_HALF + 0.5], [0.0], [1.0], 1.0, 0.0, 0.0, CAR, CFG))
    assert math.isinf(mover_contact([x0], [BODY_HALF + 0.5], [0.0], [0.0], 1.0, 0.0, 0.0, CAR, CFG))
    assert math.isinf(mover_contact([x0], [BODY_HALF + 0.5], [0.0], [-1.0], REST_SPEED, 0.0, 0.0, CAR, CFG))
    # far away it meets the car only after it could be at rest: not a reason to stop yet
    assert math.isinf(mover_contact([x0 + 1.0], [BODY_HALF + 3.0], [0.0], [-1.0], 1.0, 0.0, 0.0, CAR, CFG))
    # a longer lead (a slower LiDAR) reaches farther
    lead = mover_contact([x0 + 0.5], [BODY_HALF + 0.9], [0.0], [-1.0], 1.0, 0.0, 0.0, CAR, CFG, lead=0.4)
    assert math.isfinite(lead)


@pytest.mark.parametrize("bad", [
    dict(x=[math.nan]), dict(x=[1.0, 2.0]), dict(x=[]), dict(speed=math.nan), dict(speed="fast"),
    dict(steering=math.inf), dict(steering_now=None), dict(lead=math.nan), dict(lead="x"),
])
def test_mover_contact_never_raises(bad):
    args = dict(x=[0.5], y=[0.5], vx=[0.0], vy=[-1.0], speed=1.0, steering=0.0, steering_now=0.0, lead=0.025)
    args.update(bad)
    t = mover_contact(args["x"], args["y"], args["vx"], args["vy"], args["speed"], args["steering"],
                      args["steering_now"], CAR, CFG, lead=args["lead"])
    assert isinstance(t, float) and (math.isinf(t) or 0.0 <= t <= 5.0)


def test_predict_movers_must_be_a_bool():
    with pytest.raises(ValueError, match="predict_movers"):
        SafetyConfig(predict_movers=1)


def test_after_a_gap_a_mover_stop_waits_for_the_tracker_to_see_again():
    # held by a person walking at the car's flank; then 0.3 s without scans (the tracker starts again: no velocity
    # for its baseline): the stop is not released on scans that cannot show motion yet
    angles = beam_angles(1081)[0]
    mon = SafetyMonitor(CAR, SafetyConfig(release_time=0.05))

    def scan(t):
        return segments_scan(angles, np.concatenate((WALL_RIGHT, box_segments(0.3, 1.2 - 1.0 * t, PERSON))),
                             (CAR.lidar_x, 0.0, 0.0))

    t, verdict = 0.0, None
    while t < 0.6:
        verdict = mon.check(scan(t), angles, 1.0, t)
        if verdict.stop:
            break
        t += 0.025
    assert verdict is not None and verdict.reason == "mover"
    t += 0.3  # the gap
    resumed = t
    for _ in range(6):  # 0.15 s of scans at rest, less than the tracker's baseline (0.2 s)
        assert mon.check(scan(t), angles, 0.0, t, command_speed=1.0).stop, t
        t += 0.025
    # ... and once they have gone and the tracker has watched for its baseline, it drives on
    wall_only = segments_scan(angles, WALL_RIGHT, (CAR.lidar_x, 0.0, 0.0))
    released = None
    for _ in range(40):
        if not mon.check(wall_only, angles, 0.0, t, command_speed=1.0).stop:
            released = t
            break
        t += 0.025
    assert released is not None and released >= resumed + movers_module.BASELINE - 1e-9


def _held_by_a_walker(config: SafetyConfig):
    """A monitor that stopped ("mover") for a person walking at the car's flank at 1 m/s -> (monitor, stamp, angles)."""
    angles = beam_angles(1081)[0]
    mon = SafetyMonitor(CAR, config)
    t = 0.0
    while t < 0.6:
        r = segments_scan(angles, np.concatenate((WALL_RIGHT, box_segments(0.3, 1.2 - 1.0 * t, PERSON))),
                          (CAR.lidar_x, 0.0, 0.0))
        if mon.check(r, angles, 1.0, t).stop:
            return mon, t, angles
        t += 0.025
    raise AssertionError("no stop")


@pytest.mark.parametrize("how", ["prediction_off", "no_returns"])
def test_a_mover_hold_is_not_kept_for_ever_when_the_tracker_cannot_watch(how):
    # turned off at runtime (the node's `ros2 param set`), or scans without any return: nothing can show the
    # walker any more, so the hold does not wait for a tracker that never starts; the person has gone
    mon, t, angles = _held_by_a_walker(SafetyConfig(release_time=0.05))
    if how == "prediction_off":
        mon.configure(SafetyConfig(release_time=0.05, predict_movers=False))
        scan = segments_scan(angles, WALL_RIGHT, (CAR.lidar_x, 0.0, 0.0))
    else:
        scan = np.full(angles.shape, np.inf)
    released = None
    for k in range(1, 40):
        if not mon.check(scan, angles, 0.0, t + 0.025 * k, command_speed=1.0).stop:
            released = 0.025 * k
            break
    assert released is not None and released <= 0.3, released


@pytest.mark.parametrize("measured", [np.False_, 0, None])
def test_speed_measured_reads_falsy_values_as_not_measured(measured, monkeypatch):
    seen = []
    mon = SafetyMonitor(CAR, CFG)
    orig = mon._movers.update

    def spy(*a, **k):
        seen.append(k.get("measured"))
        return orig(*a, **k)

    monkeypatch.setattr(mon._movers, "update", spy)
    angles = beam_angles(1081)[0]
    mon.check(segments_scan(angles, WALL_RIGHT, (CAR.lidar_x, 0.0, 0.0)), angles, 1.0, 0.0, speed_measured=measured)
    assert seen == [False]
