"""The clearing shift: smallest, keeps the shape, and does nothing when nothing is near."""

from __future__ import annotations

import numpy as np

from swarmctl.control.clearance import clearance, clearing_shift
from swarmctl.control.formation import desired_positions, formation_offsets


def test_no_shift_when_every_slot_is_already_clear():
    slots = desired_positions(np.zeros(3), formation_offsets("row", 3, 3.0), 0.0, 5.0)
    assert np.all(clearing_shift(slots, np.array([[20.0, 0.0, -5.0]]), 2.5) == 0.0)
    assert np.all(clearing_shift(slots, np.empty((0, 3)), 2.5) == 0.0)


def test_the_shift_clears_every_slot_and_is_the_smallest_on_its_rings():
    slots = desired_positions(np.zeros(3), formation_offsets("wedge", 3, 3.0), 0.0, 5.0)
    lost = np.array([[0.0, 1.5, -5.0]])
    assert clearance(slots, lost) < 1.0
    shift = clearing_shift(slots, lost, 2.5, step_m=0.25)
    assert shift[2] == 0.0
    assert clearance(slots + shift, lost) >= 2.5
    # nothing on the ring before (any direction of 32) would have done
    r = np.linalg.norm(shift) - 0.25
    angles = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    inner = [clearance(slots + [r * np.cos(a), r * np.sin(a), 0.0], lost) for a in angles]
    assert max(inner) < 2.5
    # the shape is kept: the same distances between slots
    d = lambda p: np.linalg.norm(p[:, None] - p[None], axis=2)
    np.testing.assert_allclose(d(slots + shift), d(slots))
