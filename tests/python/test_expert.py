"""The expert demonstrator: the planner under a hidden, situation-dependent theta*."""

from __future__ import annotations

import numpy as np
import pytest

from dse.driver import validate_odometry
from dse.expert import drive_expert, hidden_theta
from dse.scenarios import default_course, write_scenario


def test_hidden_theta_differs_per_situation():
    th = hidden_theta()
    assert sorted(th) == [1, 2, 3, 4]
    assert all((t > 0).all() and t.shape == (15,) for t in th.values())
    assert not np.allclose(th[1], th[4])


def test_expert_drives_forward_with_valid_odometry(tmp_path):
    course = default_course()
    path = tmp_path / "course.json"
    write_scenario(course, path)
    odo = drive_expert(course, str(path), max_cycles=40, policies=256, seed=3)
    assert len(odo.t) == 40
    validate_odometry(odo)
    assert np.all(np.diff(odo.s) >= -1e-3), "it follows the route forward"
    assert odo.s[-1] - odo.s[0] > 10.0
    assert set(np.unique(odo.situation)) <= {0, 1, 2, 3, 4}
    again = drive_expert(course, str(path), max_cycles=40, policies=256, seed=3)
    np.testing.assert_array_equal(odo.x, again.x)  # seeded: reproducible
    with pytest.raises(ValueError, match="beta must be positive"):
        drive_expert(course, str(path), beta=0.0)
