"""GPS time conversions against Python's datetime."""

from __future__ import annotations

from datetime import datetime, timedelta

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from dr_fg.gnss.time import calendar, gps_seconds, week_and_seconds

GPS_EPOCH = datetime(1980, 1, 6)


@given(st.datetimes(min_value=datetime(1980, 1, 6), max_value=datetime(2150, 12, 31)))
def test_gps_seconds_match_datetime_and_invert(dt):
    t = gps_seconds(dt.year, dt.month, dt.day, dt.hour, dt.minute, dt.second + dt.microsecond * 1e-6)
    delta = dt - GPS_EPOCH
    assert abs(t - (delta.days * 86400 + delta.seconds + delta.microseconds * 1e-6)) < 1e-6
    y, mo, d, h, mi, s = calendar(t, decimals=6)
    back = datetime(int(y), int(mo), int(d), int(h), int(mi)) + timedelta(seconds=float(s))
    assert abs((back - dt).total_seconds()) < 1e-6


def test_vectorised_and_rounding_carries_into_the_minute():
    t = gps_seconds([2020, 2020], [6, 12], [25, 31], [0, 23], [59, 59], [59.99999996, 59.99999999])
    y, mo, d, h, mi, s = calendar(t)
    assert (y.tolist(), mo.tolist(), d.tolist(), h.tolist(), mi.tolist()) == (
        [2020, 2021],
        [6, 1],
        [25, 1],
        [1, 0],
        [0, 0],
    )
    np.testing.assert_array_equal(s, [0.0, 0.0])


def test_week_and_seconds():
    week, sow = week_and_seconds(gps_seconds(2020, 6, 25, 1, 2, 3.5))
    assert week == 2111 and sow == 4 * 86400 + 3600 + 123.5
