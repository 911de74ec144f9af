"""The approach filter (beyond the paper): inside the safe distance no command closes on a neighbour."""

import numpy as np

from swarmctl.control.law import FormationLaw, default_params, make_controller
from swarmctl.control.repulsion import RepulsionParams, remove_approach


def test_remove_approach_drops_only_the_closing_part():
    positions = np.array([[0.0, 0.0, -5.0], [1.5, 0.0, -5.0], [10.0, 0.0, -5.0]])
    command = np.array([[2.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-3.0, 0.0, 0.0]])
    out = remove_approach(positions, command, safe_distance_m=2.0)
    # vehicle 0 heads at 1 (north): its north part goes, east stays; vehicle 1 moves away north: kept
    np.testing.assert_allclose(out[0], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(out[1], [1.0, -1.0, 0.0])
    np.testing.assert_allclose(out[2], command[2])  # 8.5 m away: untouched


def test_remove_approach_both_ways():
    positions = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    command = np.array([[0.0, 2.0, 0.0], [0.0, -2.0, 0.0]])  # head-on
    out = remove_approach(positions, command, 2.0)
    np.testing.assert_allclose(out, 0.0)


def test_law_applies_the_filter_only_when_asked():
    desired = np.array([[3.0, 0.0, -5.0], [-3.0, 0.0, -5.0]])  # the two swap places through each other
    measured = np.array([[-0.6, 0.0, -5.0], [0.6, 0.0, -5.0]])
    results = {}
    for flag in (False, True):
        params = default_params("adrc")
        law = FormationLaw(
            make_controller("adrc", params, 0.05, 2),
            RepulsionParams(gain=0.1, safe_distance_m=2.0, approach_filter=flag),
            np.asarray(params.u_max),
        )
        law.controller.reset(measured)
        for _ in range(10):
            out = law.step(desired, measured)
        results[flag] = out.command
    closing = lambda c: c[0, 0] - c[1, 0]  # > 0: vehicle 0 north-bound faster than vehicle 1
    assert closing(results[False]) > 0.1  # weak repulsion alone lets them close
    assert closing(results[True]) <= 1e-9
