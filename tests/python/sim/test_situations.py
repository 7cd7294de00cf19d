"""The online situation labels (``dse._core.SituationRule``) as the buffer builder uses them:
nothing after a cycle's time changes its label; on the synthetic course they mostly agree with
the course pieces (the expert's truth), which are places on the map."""

from __future__ import annotations

import numpy as np
import pytest

import dse
from dse import _core
from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import online_situations


@pytest.fixture(scope="module")
def course_drive(tmp_path_factory):
    scenario = default_course()
    path = tmp_path_factory.mktemp("course") / "course.json"
    write_scenario(scenario, path)
    odo = drive(scenario, DriverStyle.calm(), seed=0, max_time_s=240.0)
    return dse.Scenario.load(str(path)), odo


def test_a_label_reads_nothing_after_its_sample(course_drive):
    core, odo = course_drive
    rule = _core.SituationRule(core.route())
    full = online_situations(core, odo)
    for k in (0, 50, 400, 901, len(odo) // 2, len(odo) - 2):
        head = _core.label_drive(rule, odo.t[: k + 1], odo.s[: k + 1], odo.v[: k + 1])
        np.testing.assert_array_equal(head, full[: k + 1])
        # Overwriting the future (standing from k + 1 on) leaves labels 0..k alone.
        v = odo.v.copy()
        v[k + 1 :] = 0.0
        s = odo.s.copy()
        s[k + 1 :] = s[k]
        np.testing.assert_array_equal(_core.label_drive(rule, odo.t, s, v)[: k + 1], full[: k + 1])


def test_other_road_users_are_read_at_the_cycle_time_only(straight):
    rule = _core.SituationRule(straight.route())
    # A car standing 12 m ahead of s = 20 m until t = 5 s; then it drives off, or it stays.
    stays = np.zeros((4, 5))
    stays[:, 0] = [0.0, 5.0, 5.1, 9.0]
    stays[:, 1] = 32.0
    leaves = stays.copy()
    leaves[2:, 1:] = [[33.0, 0.0, 0.0, 10.0], [72.0, 0.0, 0.0, 10.0]]
    t = np.arange(0.0, 9.0, 0.1)
    s, v = np.full_like(t, 20.0), np.full_like(t, 6.0)
    a = _core.label_drive(rule, t, s, v, [dse.RoadUser(1, 4.5, 1.8, stays)])
    b = _core.label_drive(rule, t, s, v, [dse.RoadUser(1, 4.5, 1.8, leaves)])
    before = t <= 5.0 + 1e-9
    np.testing.assert_array_equal(a[before], b[before])
    assert set(a[before]) == {3}  # a queue ahead: stop / start
    assert set(b[t > 5.05]) == {4}  # it has left: lane following


def test_online_labels_mostly_agree_with_the_course_pieces(course_drive):
    """Measured on this drive: 94-95 % (the demo's drives 94.6 %); every label occurs."""
    core, odo = course_drive
    online = online_situations(core, odo)
    pieces = np.asarray(odo.situation)
    inside = pieces > 0
    assert set(online) == {1, 2, 3, 4}
    assert np.mean(online[inside] == pieces[inside]) >= 0.9


def test_bad_drives_and_parameters_are_refused_by_name(straight):
    rule = _core.SituationRule(straight.route())
    t = np.array([0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match=r"v\[2\] must be finite"):
        _core.label_drive(rule, t, np.zeros(3), np.array([0.0, 1.0, np.nan]))
    with pytest.raises(ValueError, match=r"t\[1\]"):
        _core.label_drive(rule, t[::-1], np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="one entry per sample"):
        _core.label_drive(rule, t, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="s_m must be finite"):
        rule.label(float("nan"), 1.0, 0.0)
    params = _core.SituationParams()
    params.reach_time_s = 0.0
    with pytest.raises(ValueError, match="reach_time_s must be > 0"):
        _core.SituationRule(straight.route(), params)
