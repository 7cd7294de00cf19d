"""Windowed least-squares slopes of recorded series."""

from __future__ import annotations

import numpy as np
import pytest

from dse.util.series import robust_slope, window_slope


def test_a_line_has_its_slope_in_every_window_the_ends_included() -> None:
    t = 1000.0 + 0.1 * np.arange(30)  # a recording's clock: no cancellation
    y = 2.5 * t - 7.0
    assert window_slope(t, y, 0.25, 0.25) == pytest.approx(np.full(30, 2.5), abs=1e-6)
    # One-sided windows: the sample at the open end has no neighbour, and no slope.
    assert window_slope(t, y, 0.0, 1.0)[:-1] == pytest.approx(np.full(29, 2.5), abs=1e-6)
    assert window_slope(t, y, 1.0, 0.0)[1:] == pytest.approx(np.full(29, 2.5), abs=1e-6)
    assert window_slope(t, y, 0.0, 1.0)[-1] == 0.0 == window_slope(t, y, 1.0, 0.0)[0]


def test_the_fit_averages_the_noise_a_one_step_difference_keeps() -> None:
    rng = np.random.default_rng(0)
    t = 0.1 * np.arange(400)
    y = 0.3 * t + rng.normal(0.0, 0.01, t.shape)  # a heading with 0.01 rad of noise
    one_step = np.gradient(y, t)
    fitted = window_slope(t, y, 0.25, 0.25)
    assert np.std(fitted - 0.3) < 0.5 * np.std(one_step - 0.3)
    assert abs(np.mean(fitted) - 0.3) < 0.01


def test_a_window_of_one_sample_has_no_slope_and_bad_input_is_named() -> None:
    t = np.array([0.0, 1.0, 2.0])
    assert window_slope(t, np.array([0.0, 5.0, 1.0]), 0.0, 0.0).tolist() == [0.0, 0.0, 0.0]
    assert window_slope(np.zeros(0), np.zeros(0), 1.0, 1.0).shape == (0,)
    with pytest.raises(ValueError, match="equal 1-D shapes"):
        window_slope(t, np.zeros(2), 1.0, 1.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        window_slope(np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.0, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        window_slope(t, np.zeros(3), -1.0, 1.0)


def test_the_robust_slope_ignores_a_short_dip_a_least_squares_line_follows() -> None:
    t = 0.1 * np.arange(21)
    v = np.full(21, 13.0)
    v[6:10] = [11.5, 10.0, 11.0, 12.3]  # NGSIM: 3 m/s lost and found within 0.4 s
    assert abs(robust_slope(t, v)) < 0.3
    assert np.polyfit(t[:11], v[:11], 1)[0] < -1.0  # what a 1 s least-squares fit reads
    assert robust_slope(t, 2.0 * t + 1.0) == pytest.approx(2.0)
    assert robust_slope(t[:1], v[:1]) == 0.0
    with pytest.raises(ValueError, match="strictly increasing"):
        robust_slope(np.zeros(3), np.zeros(3))
