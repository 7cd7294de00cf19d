"""Scores of closed-loop drives among recorded traffic (dse.eval.traffic_metrics) on hand-made
drives: collisions and their fault, initial overlaps, curb contacts, red lights, ADE, progress,
and the box checks of the bindings they rest on."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dse
from dse import _core
from dse.data.scenario import read_scenario
from dse.data.trajectory import Drive
from dse.eval.closed_loop_metrics import Course
from dse.eval.traffic_metrics import SHORTFALLS, score_drive

DATA = Path(__file__).parents[2] / "data"
VEHICLE = dse.PlannerParams().vehicle
C = 0.5 * VEHICLE.wheelbase_m  # rear axle to centre


def _straight(users: list[dict[str, Any]]) -> tuple[dict[str, Any], Any, Course]:
    doc = copy.deepcopy(dict(read_scenario(DATA / "straight.json")))
    doc["road_users"] = users
    return doc, _core.Scenario.from_json(json.dumps(doc)), Course(doc, VEHICLE)


def _user(uid: int, x0: float, y0: float, vx: float, vy: float = 0.0, n: int = 120) -> dict:
    t = 0.1 * np.arange(n)
    yaw = math.atan2(vy, vx) if vx or vy else 0.0
    rows = [[ti, x0 + vx * ti, y0 + vy * ti, yaw, math.hypot(vx, vy)] for ti in t]
    return {"id": uid, "type": "car", "length_m": 4.5, "width_m": 1.8, "trajectory": rows}


def _drive(x0: float, v: float, n: int, y: float = 0.0, vy: float = 0.0) -> Drive:
    """Rear axle from x0 at speed v along +x (and vy across), 0.1 s samples."""
    t = 0.1 * np.arange(n)
    yaw = np.full(n, math.atan2(vy, v) if v else 0.0)
    speed = np.full(n, math.hypot(v, vy))
    zeros = np.zeros(n)
    return Drive(t=t, x=x0 + v * t, y=y + vy * t, yaw=yaw, v=speed, a=zeros, steer=zeros)


def _score(doc: Any, core: Any, course: Course, human: Drive, drive: Drive) -> Any:
    labels = np.full(len(human.t), 4)
    return score_drive(course, human, drive, labels, 8.0)


def test_boxes_overlap_and_segments_through_the_bindings() -> None:
    assert _core.boxes_overlap([0, 0, 0, 4, 2], [4, 0, 0, 4, 2])  # touching
    assert not _core.boxes_overlap([0, 0, 0, 4, 2], [4.01, 0, 0, 4, 2])
    assert _core.boxes_overlap([0, 0, 0, 4.5, 1.8], [2.5, 0, math.pi / 2, 4.5, 1.8])  # a T
    assert _core.box_meets_segment([0, 0, 0.3, 4, 2], [-5, 0], [5, 0])
    with pytest.raises(ValueError, match=r"boxes_overlap\(\): a\[0\] must be finite"):
        _core.boxes_overlap([math.nan, 0, 0, 4, 2], [0, 0, 0, 4, 2])
    with pytest.raises(ValueError, match=r"length and width must be positive"):
        _core.boxes_overlap([0, 0, 0, -4, 2], [0, 0, 0, 4, 2])
    e = _core.end_circles(1.7, 2.25, 0.9)
    assert not e["contact"] and not e["clear"] and e["radius"] - 0.9 < 0.1


def test_running_into_a_standing_car_ahead_is_at_fault() -> None:
    # Centre to centre 30 m: the boxes meet after 25.5 m of travel, at sample 26 (10 m/s).
    doc, core, course = _straight([_user(7, 5.0 + C + 30.0, 0.0, 0.0)])
    human = _drive(5.0, 4.0, 60)
    s = _score(doc, core, course, human, _drive(5.0, 10.0, 40))
    assert [(c.step, c.user_id, c.kind, c.at_fault) for c in s.collisions] == [
        (26, 7, "front", True)
    ]
    assert s.metrics["collisions"] == s.metrics["at_fault_collisions"] == 1
    assert s.metrics["min_ttc_s"] == pytest.approx(0.1)
    # The human at 4 m/s stays 1.9 m short of it in 6 s; the log replay is scored by the same
    # checks.
    replay = _score(doc, core, course, human, human)
    assert replay.metrics["ade_m"] == 0.0 and replay.metrics["completed"]
    assert replay.metrics["collisions"] == 0 and replay.metrics["min_ttc_s"] > 0.1


def test_being_hit_from_behind_or_while_standing_is_not_at_fault() -> None:
    # A replayed car 10 m behind at 10 m/s; the ego crawls at 1 m/s, then stands.
    doc, core, course = _straight([_user(8, 5.0 + C - 10.0, 0.0, 10.0)])
    human = _drive(5.0, 10.0, 30)
    crawl = _score(doc, core, course, human, _drive(5.0, 1.0, 20))
    assert [(c.kind, c.at_fault) for c in crawl.collisions] == [("rear", False)]
    stand = _score(doc, core, course, human, _drive(5.0, 0.0, 20))
    assert [(c.kind, c.at_fault) for c in stand.collisions] == [("ego_stopped", False)]
    assert stand.metrics["at_fault_collisions"] == 0
    assert not stand.metrics["completed"]  # the human drove 29 m, the ego none


def test_lateral_collisions_blame_the_one_that_moved_across() -> None:
    # A car beside in the left lane (3.5 m over) at the ego's speed.
    human = _drive(5.0, 10.0, 40)
    doc, core, course = _straight([_user(9, 5.0 + C, 3.5, 10.0)])
    ego_drifts = _score(doc, core, course, human, _drive(5.0, 10.0, 40, vy=1.0))
    assert [(c.kind, c.at_fault) for c in ego_drifts.collisions] == [("lateral", True)]
    doc, core, course = _straight([_user(9, 5.0 + C, 3.5, 10.0, vy=-1.0)])
    user_drifts = _score(doc, core, course, human, _drive(5.0, 10.0, 40))
    assert [(c.kind, c.at_fault) for c in user_drifts.collisions] == [("lateral", False)]


def test_an_overlap_at_the_start_is_the_recordings_not_a_collision() -> None:
    doc, core, course = _straight([_user(3, 5.0 + C + 2.0, 0.0, 10.0)])
    human = _drive(5.0, 10.0, 20)
    s = _score(doc, core, course, human, human)
    assert s.metrics["initial_overlaps"] == 1 and s.metrics["collisions"] == 0


def test_displacement_progress_curb_and_red_light() -> None:
    doc, core, course = _straight([])
    human = _drive(5.0, 10.0, 50)
    s = _score(doc, core, course, human, _drive(5.0, 10.0, 50, y=1.0))
    assert s.metrics["ade_m"] == pytest.approx(1.0) and s.metrics["fde_m"] == pytest.approx(1.0)
    assert s.metrics["progress_ratio"] == pytest.approx(1.0, abs=1e-3)
    # The curb is at y = -1.75: 0.8 m right of the lane centre the rectangle's side is 0.05 m
    # from it, 0.9 m right 0.05 m over it.
    assert (
        _score(doc, core, course, human, _drive(5.0, 10.0, 50, y=-0.8)).metrics["curb_contacts"]
        == 0
    )
    curb = _score(doc, core, course, human, _drive(5.0, 10.0, 50, y=-0.9))
    assert curb.metrics["curb_contacts"] == 1 and curb.metrics["curb_contact_s"] > 4.5
    # Half the human's progress: not completed.
    slow = _score(doc, core, course, human, _drive(5.0, 5.0, 50))
    assert slow.metrics["progress_ratio"] == pytest.approx(0.5, abs=0.02)
    assert not slow.metrics["completed"]
    # The stop line at route s 200 m is red for t mod 40 in [23, 40): the front bumper crosses
    # it at t = 24.6 s at 8 m/s.
    late = _drive(200.0 - C - 2.25 - 8.0 * 24.6, 8.0, 260)
    red = score_drive(course, late, late, np.full(len(late.t), 4), 8.0)
    assert red.metrics["red_violations"] == 1


def test_a_drive_short_of_the_human_says_why() -> None:
    doc, core, course = _straight([])
    human = _drive(5.0, 10.0, 50)
    done = _score(doc, core, course, human, human).metrics
    assert done["completed"] and done["shortfall"] == "" and done["brake_fallbacks"] == 0
    # Driving behind the human.
    slow = _score(doc, core, course, human, _drive(5.0, 5.0, 50)).metrics
    assert slow["shortfall"] == "slower" and slow["stopped_s"] == 0.0
    # Standing 2 s (20 samples) while the human drives, then driving on.
    stop = _drive(5.0, 5.0, 50)
    stop.x[10:30], stop.v[10:30] = stop.x[10], 0.0
    stop.x[30:] -= stop.x[30] - stop.x[10]
    stopped = _score(doc, core, course, human, stop).metrics
    assert stopped["stopped_s"] == pytest.approx(2.0) and stopped["shortfall"] == "stopped"
    # A brake fallback in any cycle comes first.
    stop.fallback_brake = np.zeros(50, dtype=bool)
    stop.fallback_brake[3] = True
    braked = _score(doc, core, course, human, stop).metrics
    assert braked["brake_fallbacks"] == 1 and braked["shortfall"] == SHORTFALLS[0]
    # A drive completed in spite of a fallback has no shortfall.
    human.fallback_brake = stop.fallback_brake
    assert _score(doc, core, course, human, human).metrics["shortfall"] == ""


def test_bad_input_is_named() -> None:
    _, core, course = _straight([])
    human = _drive(5.0, 10.0, 20)
    with pytest.raises(ValueError, match=r"3 labels for 20 human samples"):
        score_drive(course, human, human, np.full(3, 4), 8.0)
    with pytest.raises(ValueError, match=r"needs >= 2 samples"):
        score_drive(course, human, _drive(5.0, 1.0, 1), np.full(20, 4), 8.0)
    with pytest.raises(ValueError, match=r"states must have shape \(3, 6\), got \(20, 6\)"):
        _core.drive_contacts(core, np.zeros(3), np.zeros((20, 6)), VEHICLE)
    bad = np.zeros((20, 6))
    bad[4, 3] = math.nan
    with pytest.raises(ValueError, match=r"sample 4"):
        _core.drive_contacts(core, 0.1 * np.arange(20), bad, VEHICLE)
