"""Scenario JSON and the road model through the bindings."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dse


def _doc(data_dir):
    return json.loads((data_dir / "straight.json").read_text())


def test_load_and_round_trip(straight, data_dir):
    assert straight.name == "straight-two-lanes"
    assert len(straight.road.lanes) == 4
    assert straight.route().length == pytest.approx(300.0)
    again = dse.Scenario.from_json(straight.to_json())
    assert json.loads(again.to_json()) == json.loads(straight.to_json())
    assert again.route().stop_line_s() == pytest.approx([200.0])


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(version=3), r"scenario.version must be in \[1, 2\], got 3"),
        (lambda d: d.update(format="other"), r"scenario.format must be \"dse-scenario\""),
        (lambda d: d.pop("lanes"), r"scenario.lanes is missing"),
        (
            lambda d: d["lanes"][2].update(width_m=-1),
            r"lanes\[2\].width_m must be positive, got -1",
        ),
        (lambda d: d["lanes"][0].update(successors=[99]), "unknown successor lane 99"),
        (lambda d: d.update(route=[2, 1]), "lane 1 is not a successor of lane 2"),
        (lambda d: d.update(lanes=[]), "lanes must hold at least one lane, got 0"),
        (lambda d: d["ego"].update(v=-3), r"ego.v must be >= 0, got -3"),
        (lambda d: d["lanes"][0].update(centerline=[[0, 0], [0, 0]]), "coincide"),
        (lambda d: d["lanes"][0].update(centerline=[[0, 0], [1]]), r"must be a pair \[x, y\]"),
        (lambda d: d["stop_lines"][0].update(s_m=1e4), r"s_m must be in \[0, 150\]"),
        (
            lambda d: d["stop_lines"][0]["light"].update(green_s=100),
            r"light.green_s must be in \[0, cycle_s\]",
        ),
        (lambda d: d["segments"][0].update(situation=7), r"situation must be in 1..4, got 7"),
    ],
)
def test_bad_scenarios_name_the_field(data_dir, mutate, match):
    doc = _doc(data_dir)
    mutate(doc)
    with pytest.raises(ValueError, match=match):
        dse.Scenario.from_json(json.dumps(doc))


def test_malformed_json_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="malformed JSON"):
        dse.Scenario.from_json("{not json")
    with pytest.raises(ValueError, match=r"missing\.json: cannot read the file"):
        dse.Scenario.load(str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "dse-scenario", "version": 1}')
    with pytest.raises(ValueError, match=f"{bad}.*scenario.lanes is missing"):
        dse.Scenario.load(str(bad))


def test_construct_from_python_and_plan(theta):
    line = dse.Polyline(np.array([[0.0, 0.0], [200.0, 0.0]]))
    lane = dse.Lane(id=1, centerline=line, width_m=3.5, speed_limit_mps=10.0)
    curbs = [
        dse.Boundary(1, dse.Polyline(np.array([[0.0, -1.75], [200.0, -1.75]]))),
        dse.Boundary(2, dse.Polyline(np.array([[0.0, 1.75], [200.0, 1.75]]))),
    ]
    road = dse.RoadModel([lane], curbs)
    scenario = dse.Scenario(road, [1], dse.VehicleState(x=2.0, v=8.0), name="py")
    params = dse.PlannerParams()
    params.tree.branching = [8, 4, 2, 2]
    ps = dse.Planner(scenario, params).plan(scenario.ego, theta, 0.0)
    assert ps.status == dse.PlanStatus.OK
    with pytest.raises(ValueError, match="unknown successor lane 5"):
        dse.RoadModel([dse.Lane(id=1, centerline=line, successors=[5])])
    with pytest.raises(ValueError, match=r"points must have shape \(N, 2\), got \(3,\)"):
        dse.Polyline(np.zeros(3))


def test_frenet_projection_and_lights(straight):
    route = straight.route()
    f = route.project([120.0, 0.5])
    assert f.s == pytest.approx(120.0) and f.d == pytest.approx(0.5)
    stop = straight.road.stop_lines[0]
    assert stop.state_at(5.0) == dse.LightState.GREEN
    assert stop.state_at(21.0) == dse.LightState.YELLOW
    assert stop.state_at(30.0) == dse.LightState.RED
    assert stop.state_at(45.0) == dse.LightState.GREEN  # next cycle
