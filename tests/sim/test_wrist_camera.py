"""The wrist camera sees the fingertips and the workpiece, not the embodiment's own links."""

from __future__ import annotations

import pytest

import vtbench
from vtbench.sim.embodiments import EMBODIMENTS
from vtbench.sim.wrist import wrist_frame


@pytest.mark.parametrize("embodiment", sorted(EMBODIMENTS))
@pytest.mark.parametrize("env_id", vtbench.env_ids())
def test_wrist_frame_shows_fingertips_not_links(env_id, embodiment):
    f = wrist_frame(env_id, embodiment, size=64, steps=30)
    assert not f.around, f"the wrist camera sits inside {f.around}"
    assert f.shares.link <= 0.02, (
        f"{f.shares.link:.1%} of the wrist frame is the embodiment's links"
    )
    assert f.shares.own_top_half <= 0.02, "the embodiment shows in the top half of the wrist frame"
    assert f.shares.finger_bottom_quarter >= 0.05, "no fingertips at the bottom of the wrist frame"
