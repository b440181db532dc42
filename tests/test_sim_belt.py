"""The belt model: a tensioned string, smooth under a corner (no snagging steps)."""

from __future__ import annotations

import numpy as np

from beltgrip.hand import load_hand
from beltgrip.sim.model import BELT_SEGMENT_ROUNDING, BELT_TENSION_N
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()


def test_a_corner_dents_the_belt_smoothly() -> None:
    """A square pinched at its corners (45 deg): the neighbours of the pressed segment
    deflect too, and no step between neighbours exceeds the ramp a corner can ride
    (a third of the capsule rounding); the Winkler bed left the full deflection as one
    step."""
    sim = Simulator(HAND, sample("square"), SimParams(init_angle_deg=45.0), seed=0)
    seg = HAND.geometry.belt_length_mm / sim.params.belt_segments
    for d in sim.belt_deflection_mm():
        k = int(np.argmax(d))
        assert d[k] > 0.5
        assert d[k - 1] > 0.3 * d[k] and d[k + 1] > 0.3 * d[k]
        assert np.abs(np.diff(d)).max() < seg * BELT_SEGMENT_ROUNDING / 3


def test_point_stiffness_is_the_strings() -> None:
    """Force over deflection at a mid-span corner is the string's T L / (a (L - a)),
    within the discretisation and contact's 35 %."""
    sim = Simulator(HAND, sample("square"), SimParams(init_angle_deg=45.0), seed=0)
    L = HAND.geometry.belt_length_mm
    d = sim.belt_deflection_mm()[0]
    k = int(np.argmax(d))
    a = L / 2 + (HAND.geometry.belt_mid_y_mm - sim.seg_y_mm[k])  # from the top idler
    expected_n_per_mm = BELT_TENSION_N * L / (a * (L - a))
    measured = sim.grasp_force_n()[0] / d[k]
    assert abs(measured / expected_n_per_mm - 1) < 0.35
