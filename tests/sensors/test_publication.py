"""Sensors publish at their spec's rate on the control grid, not at a rate rounded to it."""

from __future__ import annotations

import pytest

from vtbench.data.verify import expected_publications
from vtbench.sensors.specs import SENSORS


@pytest.mark.parametrize("name", sorted(SENSORS))
@pytest.mark.parametrize("control_hz", [60.0, 50.0])
def test_fields_per_second_equal_the_spec_rate(name, control_hz):
    rate = SENSORS[name].rate_hz
    seconds = 10
    n = int(seconds * control_hz)
    published = expected_publications(n, 1.0 / control_hz, rate) - 1  # minus the reset field
    assert published == pytest.approx(min(rate, control_hz) * seconds, abs=1)
