"""The planner's rasters, as seen from Python."""

from __future__ import annotations

import numpy as np
import pytest

import dse


def test_channels_match_geometry(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    planner.plan(straight.ego, theta, 0.0)
    maps = planner.feature_maps()
    assert maps.cells == 600 and maps.resolution_m == pytest.approx(0.2)
    assert maps.built and maps.build_ms > 0
    lateral = maps.sample(30.0, 0.7)
    names = list(dse.MAP_CHANNELS)
    assert lateral[names.index("lateral")] == pytest.approx(0.7, abs=0.1)
    # Curbs at y = -1.75 and y = 5.25: at y = 0.7 the nearest is 2.45 m away.
    assert lateral[names.index("curb")] == pytest.approx(2.45, abs=0.15)
    assert lateral[names.index("dir_cos")] == pytest.approx(1.0, abs=1e-3)
    assert lateral[names.index("speed_limit")] == pytest.approx(13.89, abs=1e-3)
    assert maps.sample(1e4, 0.0) is None
    img = maps.channel("drivable")
    assert img.shape == (600, 600) and set(np.unique(img)) <= {0.0, 1.0}
    with pytest.raises(ValueError, match="unknown channel"):
        maps.channel("nope")
