"""The traffic-light schedule has one home, the C++ TrafficLight: the Python helpers call it."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

import dse
from dse.data.scenario import light_state, light_state_at, traffic_light

STOP = {"id": 1, "lane": 1, "s_m": 10.0}


def _schedule(t: float, cycle: float, offset: float, green: float, yellow: float) -> int:
    """The documented rule (docs/scenario-format.md), as a reference."""
    phase = (t + offset) % cycle
    return 0 if phase < green else (1 if phase < green + yellow else 2)


@settings(max_examples=200, deadline=None)
@given(
    t=st.floats(-500.0, 500.0),
    cycle=st.floats(1.0, 120.0),
    offset=st.floats(-60.0, 60.0),
    green_share=st.floats(0.0, 1.0),
    yellow_share=st.floats(0.0, 1.0),
)
@example(t=0.0, cycle=51.99529179517362, offset=1.0, green_share=0.375, yellow_share=1.0)
def test_light_state_follows_the_schedule(t, cycle, offset, green_share, yellow_share) -> None:
    green = green_share * cycle
    yellow = yellow_share * (cycle - green)
    while green + yellow > cycle:  # a rounding past the cycle, which the reader refuses
        yellow = float(np.nextafter(yellow, 0.0))
    stop = {
        **STOP,
        "light": {"cycle_s": cycle, "offset_s": offset, "green_s": green, "yellow_s": yellow},
    }
    want = _schedule(t, cycle, offset, green, yellow)
    phase = (t + offset) % cycle
    if min(abs(phase - green), abs(phase - green - yellow), phase, cycle - phase) < 1e-9:
        return  # on a boundary float rounding may fall either way
    assert light_state_at(stop, t) == want
    assert light_state(stop, np.array([t, t]))[1] == want


def test_the_helpers_are_the_bound_cpp_light() -> None:
    stop = {**STOP, "light": {"cycle_s": 60.0, "green_s": 30.0, "yellow_s": 3.0, "offset_s": 5.0}}
    light = traffic_light(stop)
    assert isinstance(light, dse.TrafficLight)
    times = np.linspace(-100.0, 100.0, 401)
    cpp = np.array([int(light.state_at(float(x))) for x in times])
    np.testing.assert_array_equal(light_state(stop, times), cpp)
    assert light_state(stop, times.reshape(-1, 1)).shape == (401, 1)


def test_a_stop_line_without_a_light_is_green() -> None:
    assert traffic_light(STOP) is None
    assert light_state_at(STOP, 12.0) == 0
    np.testing.assert_array_equal(light_state(STOP, np.arange(3.0)), [0, 0, 0])
