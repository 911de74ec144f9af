"""The flight figures say what happened: overruns from compute time too, a collision's closest distance."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from swarmctl.report import LoopStats, SeparationTracker, StepMetrics


def test_a_tick_whose_compute_exceeds_the_period_is_an_overrun_even_in_simulated_time() -> None:
    stats = LoopStats(rate_hz=20.0)
    for k, compute in enumerate([0.01, 0.06, 0.049, 0.2]):
        stats.record(k * 0.05, compute)  # simulated time: every tick on its deadline
    assert stats.overruns == 2
    assert stats.as_dict()["overruns"] == 2
    stats.record(0.30, 0.01)  # on time again after the slow one
    stats.record(0.35, 0.01, missed=2)  # real time: two deadlines passed before this (fast) tick
    stats.record(0.40, 0.06, missed=1)  # late and slow: one tick that did not keep the period
    assert (stats.overruns, stats.late, stats.slow) == (4, 3, 3)
    stats.record(0.50, 0.01, missed=1)  # late because the tick before was slow: that tick's overrun, once
    assert (stats.overruns, stats.late) == (4, 4)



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


def _fly_pair(tracker: SeparationTracker, gaps: list[float]) -> list[list[tuple[int, int]]]:
    """Feed two vehicles ``gap`` apart at t = 0, 1, 2, ...; the near misses that began at each tick."""
    began = []
    for t, gap in enumerate(gaps):
        tracker.update(float(t), np.array([[0.0, 0.0, -5.0], [gap, 0.0, -5.0]]))
        began.append(list(tracker.new_near_misses))
    return began


def test_a_near_miss_is_one_event_per_episode_with_its_closest_distance() -> None:
    tracker = SeparationTracker(collision_distance_m=1.0, names=["uav1", "uav2"], near_miss_m=1.5)
    began = _fly_pair(tracker, [3.0, 1.4, 1.2, 1.3, 1.45, 2.0, 1.45, 3.0])
    assert [(e["t_s"], e["vehicles"], e["distance_m"]) for e in tracker.near_miss_events] == [
        (1.0, ["uav1", "uav2"], 1.2),
        (6.0, ["uav1", "uav2"], 1.45),
    ]
    assert [k for k, pairs in enumerate(began) if pairs] == [1, 6] and began[1] == [(0, 1)]
    assert tracker.events == []  # never within the collision distance


def test_a_pair_hovering_at_the_near_miss_distance_is_one_near_miss() -> None:
    # 1.49 / 1.52 / 1.48 ... crosses 1.5 m every tick, but never gets past 1.5 + the hysteresis (0.1 m)
    tracker = SeparationTracker(collision_distance_m=1.0, names=["a", "b"], near_miss_m=1.5)
    began = _fly_pair(tracker, [3.0, *[1.49, 1.52, 1.48, 1.57] * 5, 1.59])
    assert len(tracker.near_miss_events) == 1 and sum(map(len, began)) == 1
    assert tracker.near_miss_events[0]["distance_m"] == 1.48
    # past the hysteresis it is over: the next approach is a new near miss
    _fly_pair(tracker, [1.6, 1.45])
    assert len(tracker.near_miss_events) == 2
    assert tracker.hysteresis_m == 0.1


def test_a_pair_jittering_about_the_collision_distance_is_one_collision() -> None:
    tracker = SeparationTracker(collision_distance_m=1.0, names=["a", "b"], near_miss_m=1.5)
    _fly_pair(tracker, [3.0, *[0.99, 1.01, 0.97, 1.08] * 5, 1.09])
    assert [(e["t_s"], e["distance_m"]) for e in tracker.events] == [(1.0, 0.97)]  # not one per dip below 1 m
    _fly_pair(tracker, [1.11, 0.95])  # past the hysteresis it was over: the next is a new collision
    assert len(tracker.events) == 2


def test_a_near_miss_that_collides_is_a_collision_only() -> None:
    tracker = SeparationTracker(collision_distance_m=1.0, names=["uav1", "uav2"], near_miss_m=1.5)
    began = _fly_pair(tracker, [3.0, 1.4, 0.9, 0.7, 1.2, 0.8, 1.3, 3.0])
    assert tracker.near_miss_events == []  # withdrawn: the pair collided (twice) in that one episode
    assert [(e["t_s"], e["distance_m"]) for e in tracker.events] == [(2.0, 0.7), (5.0, 0.8)]
    assert began[1] == [(0, 1)]  # it was reported as a near miss when it began, which it was then
    # straight from far apart into a collision: no near miss at all
    tracker = SeparationTracker(collision_distance_m=1.0, names=["uav1", "uav2"])
    began = _fly_pair(tracker, [3.0, 0.5, 3.0])
    assert tracker.near_miss_m == 1.5  # the default: collision distance + 0.5 m
    assert tracker.near_miss_events == [] and not any(began) and len(tracker.events) == 1


def test_near_misses_of_many_pairs_and_a_vehicle_no_longer_seen() -> None:
    names = ["uav1", "uav2", "uav3", "uav4"]
    tracker = SeparationTracker(collision_distance_m=1.0, names=names, near_miss_m=2.0)
    far = np.array([[0.0, 0.0, -5.0], [10.0, 0.0, -5.0], [20.0, 0.0, -5.0], [30.0, 0.0, -5.0]])
    tracker.update(0.0, far)
    close = far.copy()
    close[1, 0] = 1.5  # uav2 beside uav1 (1.5 m); uav3 beside uav4 (1.8 m)
    close[2, 0] = 28.2
    tracker.update(1.0, close)
    assert tracker.new_near_misses == [(0, 1), (2, 3)]
    unseen = close.copy()
    unseen[1] = np.nan  # uav2 is down (landed): its pair is over
    tracker.update(2.0, unseen)
    tracker.update(3.0, close)
    assert tracker.new_near_misses == [(0, 1)]
    assert [e["vehicles"] for e in tracker.near_miss_events] == [["uav1", "uav2"], ["uav3", "uav4"], ["uav1", "uav2"]]
    assert tracker.min_separation_m == 1.5


def test_the_kdtree_and_every_pair_give_the_same_separation_figures_and_events() -> None:
    from swarmctl.report import min_separation

    for seed in range(12):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 90))
        names = [f"uav{k + 1}" for k in range(n)]
        cols = int(np.ceil(np.sqrt(n)))
        spacing = rng.uniform(0.8, 2.5)
        p = np.array([[k // cols * spacing, k % cols * spacing, -5.0] for k in range(n)])
        v = np.zeros_like(p)
        kinds = {"collision_distance_m": 1.0, "names": names, "near_miss_m": 1.5 if seed % 2 else None}
        pairs = SeparationTracker(**kinds, kdtree_min_vehicles=10**9)
        tree = SeparationTracker(**kinds, kdtree_min_vehicles=2)
        for t in range(100):
            v = 0.8 * v + rng.normal(0.0, 0.15, p.shape) * [1.0, 1.0, 0.2]
            p = p + v
            seen = p.copy()
            seen[rng.random(n) < 0.03] = np.nan  # a vehicle not seen for a tick
            if t == 50:
                pairs.restart()
                tree.restart()
            assert tree.update(float(t), seen) == pairs.update(float(t), seen)
            assert tree.new_near_misses == pairs.new_near_misses
            finite = seen[np.all(np.isfinite(seen), axis=1)]
            i, j = np.triu_indices(len(finite), 1)
            assert min_separation(seen) == np.linalg.norm(finite[i] - finite[j], axis=1).min()
        assert pairs.events and pairs.near_miss_events  # the walk brings pairs close
        for field in ("events", "near_miss_events", "min_separation_m", "min_pair"):
            assert getattr(tree, field) == getattr(pairs, field), field


def test_the_compiled_pair_measure_is_its_python_source_and_takes_the_first_of_equal_pairs() -> None:
    from swarmctl.report import report

    p = np.array([[0.0, 0.0, -5.0], [3.0, 0.0, -5.0], [0.0, 1.0, -5.0], [3.0, 1.0, -5.0], [9.0, 9.0, -5.0]])
    compiled, python = report._all_pairs(p, 1.5), report._all_pairs_python(p, 1.5)
    assert compiled[:3] == python[:3] == (1.0, 0, 2)  # (0, 2) and (1, 3) are both 1 m apart: the first in row order
    for a, b in zip(compiled[3:], python[3:], strict=True):
        assert_array_equal(a, b)
    assert compiled[3].tolist() == [0, 1] and compiled[4].tolist() == [2, 3]


def test_the_compiled_slot_errors_are_their_python_source() -> None:
    from swarmctl.report import report

    rng = np.random.default_rng(8)
    delta, approach = rng.normal(0.0, 0.3, (9, 3)), rng.normal(0.0, 1.0, (9, 3))
    delta[4] = np.nan  # not seen
    approach[2] = [np.inf, 0.0, 0.0]  # a direction that is no number
    compiled, python = report._slot_errors(delta, approach, 0.4), report._slot_errors_python(delta, approach, 0.4)
    assert compiled == pytest.approx(python, rel=1e-15)
    assert compiled[3] == 8 and compiled[0] == np.nanmax(np.linalg.norm(delta, axis=1))
    assert report._slot_errors(np.full((2, 3), np.nan), approach[:2], 0.4)[3:] == (0, False)


def test_a_step_measures_a_target_changed_in_place() -> None:
    metrics = StepMetrics("1:formation", "formation", "row", 0.0, tolerance_m=0.3, dwell_s=1.0)
    desired = np.zeros((2, 3))
    metrics.update(0.0, np.array([[-2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]), desired)
    desired[0, 0] = -4.0  # the same writable array, moved: a new target, approached from where they are now
    metrics.update(0.1, np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), desired)
    metrics.update(0.2, np.array([[-5.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), desired)
    assert metrics.overshoot_m == pytest.approx(1.0)  # 1 m past -4 along the new approach (north to south)


def test_a_vehicle_not_seen_when_the_target_changed_has_its_overshoot_measured_from_where_it_is_first_seen():
    metrics = StepMetrics("1:formation", "formation", "row", 0.0, tolerance_m=0.3, dwell_s=1.0)
    desired = np.zeros((2, 3))
    desired.flags.writeable = False
    metrics.update(0.0, np.array([[-2.0, 0.0, 0.0], [np.nan, np.nan, np.nan]]), desired)  # uav2 not seen yet
    metrics.update(0.1, np.array([[-1.0, 0.0, 0.0], [0.0, -2.0, 0.0]]), desired)  # seen: 2 m west of its slot
    metrics.update(0.2, np.array([[-0.5, 0.0, 0.0], [0.0, 0.8, 0.0]]), desired)  # 0.8 m past it, to the east
    assert metrics.overshoot_m == pytest.approx(0.8)
    assert metrics.max_error_m == pytest.approx(2.0)


@pytest.mark.parametrize("positions", [None, np.full((2, 3), np.nan)], ids=["no tick", "nobody seen"])
def test_a_step_in_which_nobody_was_judged_has_unknown_errors_not_zero(positions) -> None:
    metrics = StepMetrics("2:altitude", "altitude", "row", 0.0, tolerance_m=0.3, dwell_s=1.0)
    if positions is not None:
        metrics.update(0.0, positions, np.zeros((2, 3)))
    figures = metrics.as_dict()
    assert figures["max_error_m"] is None and figures["overshoot_m"] is None and figures["rms_error_m"] is None


def test_the_compiled_latency_count_is_its_python_source() -> None:
    from swarmctl.report import report

    values = np.array([0.0, 0.00005, 0.01234, -0.3, np.nan, np.inf, 1.99995, 2.5, 1e300, 0.01234])
    compiled, python = np.zeros(20_001, dtype=np.int64), np.zeros(20_001, dtype=np.int64)
    report._count(compiled, values, 1e-4)
    report._count_python(python, values, 1e-4)
    assert_array_equal(compiled, python)
    assert compiled.sum() == 8 and compiled[0] == 3 and compiled[123] == 2 and compiled[19_999] == 1
    assert compiled[-1] == 2  # 2 s and beyond


def test_latency_percentiles_come_from_a_fixed_histogram():
    from swarmctl.report.report import LatencyHistogram

    histogram = LatencyHistogram()
    assert histogram.percentile_ms(50) is None
    histogram.add(np.array([np.nan, -1.0]))  # NaN is not counted; a negative (clock) value counts as 0
    histogram.add(np.arange(1, 100) * 1e-3)  # 1 ... 99 ms
    assert histogram.percentile_ms(50) == pytest.approx(49.05, abs=0.1)
    assert histogram.percentile_ms(99) == pytest.approx(98.05, abs=0.1)
    histogram.add(np.array([5.0]))  # beyond 2 s: the overflow bin, still counted
    assert histogram.percentile_ms(100) > 2000.0
    assert histogram.counts.nbytes == 8 * (LatencyHistogram.BINS + 1)  # whatever the flight's length


def test_the_period_runs_from_tick_start_to_tick_start_and_the_handover_period_from_end_to_end() -> None:
    stats = LoopStats(rate_hz=50.0)
    # ticks start on their deadlines; the second one computes 3 ms longer than the others
    for k, compute in enumerate([0.001, 0.004, 0.001, 0.001]):
        stats.record(k * 0.02, compute, ended=k * 0.02 + compute)
    figures = stats.as_dict()
    assert stats.periods_s == pytest.approx([0.02, 0.02, 0.02])
    assert stats.handover_periods_s == pytest.approx([0.023, 0.017, 0.02])
    assert figures["period_p99_ms"] == pytest.approx(20.0)
    assert figures["handover_period_p99_ms"] > 22.9
    stats.record(0.1, 0.001, ended=0.101)  # one tick 20 ms late (a pause): the worst period says so
    assert stats.as_dict()["period_max_ms"] == pytest.approx(40.0)
    stats.restart()  # a new flight: the gap to its first tick is no period of either kind
    stats.record(5.0, 0.001)
    assert len(stats.periods_s) == len(stats.handover_periods_s) == 4
