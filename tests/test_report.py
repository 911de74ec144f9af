"""The flight figures say what happened: overruns from compute time too, a collision's closest distance."""

from __future__ import annotations

import numpy as np

from swarmctl.report import LoopStats, SeparationTracker


def test_a_tick_whose_compute_exceeds_the_period_is_an_overrun_even_in_simulated_time() -> None:
    stats = LoopStats(rate_hz=20.0)
    for k, compute in enumerate([0.01, 0.06, 0.049, 0.2]):
        stats.record(k * 0.05, compute)  # simulated time: every tick on its deadline
    assert stats.overruns == 2
    assert stats.as_dict()["overruns"] == 2
    stats.overruns = 5  # the ticker saw more missed deadlines (real time): its count stands
    assert stats.overruns == 5


def test_a_collision_reports_its_closest_distance_not_its_first_sample() -> None:
    tracker = SeparationTracker(collision_distance_m=1.0, names=["uav1", "uav2"])
    for t, gap in enumerate([3.0, 0.934, 0.6, 0.45, 0.7, 2.0, 0.8, 3.0]):
        tracker.update(float(t), np.array([[0.0, 0.0, -5.0], [gap, 0.0, -5.0]]))
    assert [(e["t_s"], e["distance_m"]) for e in tracker.events] == [(1.0, 0.45), (6.0, 0.8)]


def test_a_tick_descheduled_by_a_busy_machine_is_not_slow_by_its_cpu_time() -> None:
    stats = LoopStats(rate_hz=20.0)
    stats.record(0.0, 0.2, cpu_s=0.001)  # 200 ms of wall time, 1 ms of its own CPU
    stats.record(0.05, 0.07, cpu_s=0.06)
    assert stats.overruns == 1
