"""The random-missions benchmark: a deterministic generator of valid missions, its flights, and its table."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from swarmctl.control.formation import SHAPES
from swarmctl.mission import SPAWN_LAYOUTS, load_mission, parse_mission
from swarmctl.study.random_missions import (
    COLLISION_DISTANCE_M,
    CONFIGS,
    DEFAULT_CONFIGS,
    TABLE_ROWS,
    MissionResult,
    _near_miss_count,
    _pairs,
    format_table,
    format_worst,
    generate,
    main,
    mission_text,
    run_benchmark,
)


def _missions(count: int, seed: int = 11, vehicles: tuple[int, int] = (2, 100)):
    for index in range(count):
        draw = generate(seed, index, vehicles)
        yield draw, {c: parse_mission(mission_text(draw, c), source=f"<{index} {c}>") for c in CONFIGS}


def test_the_generator_is_deterministic_per_seed_and_index():
    # Mission 7 of seed 3 is the same whether or not others were drawn before it, and in any order.
    alone = mission_text(generate(3, 7))
    for index in (0, 1, 2, 8):
        generate(3, index)
    assert mission_text(generate(3, 7)) == alone
    assert generate(3, 7) == generate(3, 7)
    # Neighbours and other seeds draw other missions.
    assert mission_text(generate(3, 6)) != alone
    assert mission_text(generate(4, 7)) != alone


def _check(draw, flown, vehicles: tuple[int, int]) -> None:
    """One generated mission, parsed for both configurations, is what the generator promises."""
    planned, paper = flown["planned"], flown["paper"]
    assert vehicles[0] <= planned.vehicles <= vehicles[1] and planned.vehicles == draw.vehicles
    assert planned.avoidance == "planned" and paper.avoidance == "paper"
    assert planned.collision_distance_m == COLLISION_DISTANCE_M
    assert planned.spawn_spacing_m > planned.collision_distance_m
    steps = planned.steps
    assert steps[0].kind == "takeoff" and steps[-1].kind == "land"
    formations = [s for s in steps if s.kind == "formation"]
    assert 2 <= len(formations) <= 4
    for k, step in enumerate(steps):
        if step.kind == "formation":  # every formation change is followed by a settled hold
            assert steps[k + 1].kind == "hold" and steps[k + 1].until_settled
        if step.kind == "move":
            assert step.speed_mps < planned.controller_params.u_max_xy
            assert steps[k + 1].kind == "hold"
    for step in formations:  # never closer than avoidance planned holds: the collision distance + 0.5 m
        if step.offsets is None:
            assert step.spacing_m >= planned.collision_distance_m + 0.5
        else:
            slots = np.array(step.offsets)
            i, j = np.triu_indices(len(slots), 1)
            assert float(np.min(np.hypot(*(slots[i] - slots[j]).T))) >= planned.collision_distance_m + 0.5
    # The baseline is the same mission with every assignment optimal.
    base = [s for s in paper.steps if s.kind == "formation"]
    assert [s.assignment for s in base] == ["optimal"] * len(base)
    assert [replace(s, assignment="optimal", line=0) for s in formations] == [replace(s, line=0) for s in base]
    # "unplanned" is the mission as drawn under the paper's method: its own assignments, fixed by default.
    unplanned = flown["unplanned"]
    assert unplanned.avoidance == "paper"
    drawn = [f.assignment for f in draw.formations]
    assert [s.assignment for s in unplanned.steps if s.kind == "formation"] == [
        "fixed" if a == "default" else a for a in drawn
    ]


def test_every_generated_mission_parses_and_the_set_covers_what_it_should():
    shapes, kinds, layouts, assignments = set(), set(), set(), set()
    windy = gusty = 0
    count = 250
    for draw, flown in _missions(count, vehicles=(2, 40)):
        _check(draw, flown, (2, 40))
        planned = flown["planned"]
        layouts.add(planned.spawn_layout)
        kinds.update(f.kind for f in draw.formations)
        windy += planned.wind.mean != (0.0, 0.0, 0.0)
        gusty += planned.wind.gust_std > 0
        formations = [s for s in planned.steps if s.kind == "formation"]
        shapes.update(s.shape for s in formations)
        assignments.update(s.assignment for s in formations)
    assert shapes == {*SHAPES, "custom"}
    assert kinds == {*SHAPES, "slots", "polar"}
    assert layouts == set(SPAWN_LAYOUTS)
    assert assignments == {"fixed", "optimal"}
    assert 0 < gusty < windy < count


def test_missions_of_up_to_a_hundred_vehicles_parse_too():
    for draw, flown in _missions(12, seed=12, vehicles=(90, 100)):
        _check(draw, flown, (90, 100))


def test_the_vehicle_range_is_kept_and_checked():
    assert {generate(5, k, (4, 6)).vehicles for k in range(40)} == {4, 5, 6}
    assert generate(5, 0, (100, 100)).vehicles == 100
    with pytest.raises(Exception, match="vehicles"):
        generate(5, 0, (1, 4))


def test_a_tiny_benchmark_returns_what_the_table_needs():
    results = run_benchmark(2, vehicles=(2, 4), seed=1, jobs=1)
    assert [(r.index, r.config) for r in results] == [(0, "planned"), (0, "paper"), (1, "planned"), (1, "paper")]
    for r in results:
        draw = generate(1, r.index, (2, 4))
        assert r.backend == "mock" and r.vehicles == draw.vehicles and 2 <= r.vehicles <= 4
        assert r.outcome == "completed" and r.error is None
        assert math.isfinite(r.min_separation_m) and r.min_separation_m > 0
        assert r.collision_events >= r.collision_pairs >= 0 and r.near_misses >= 0
        assert len(r.settle_s) == len(draw.formations) == len(r.spacing_m)
        assert all(s is None or s >= 0 for s in r.settle_s)
        assert r.sim_s > 0 and r.wall_s > 0 and r.cpu_s > 0
    table = format_table(results)
    assert "| | planned (mock) | paper (mock) |" in table
    for row in TABLE_ROWS:
        assert f"| {row} |" in table
    assert "| missions flown | 2 | 2 |" in table


def test_near_misses_and_collisions_count_distinct_pairs():
    events = [{"t_s": 1.0, "vehicles": ["uav1", "uav2"]}, {"t_s": 2.0, "vehicles": ["uav2", "uav1"]},
              {"t_s": 3.0, "vehicles": ["uav1", "uav3"]}]  # fmt: skip
    assert _pairs(events) == 2  # uav1-uav2 came back in: one pair
    # The summary's own near misses win over ours when it has them.
    assert _near_miss_count({}, 7) == 7
    assert _near_miss_count({"near_misses": 3}, 7) == 3
    assert _near_miss_count({"near_misses": events}, 7) == 2


def _fabricated(config: str, k: int, settle_scale: float) -> MissionResult:
    """101 missions per config: min separation 0.50 + 0.01 k, settle time k (scaled); every tenth collides
    (3 events), mission 7 aborts, missions 3 and 4 never settle a second step (3 at a tight spacing)."""
    settle: tuple[float | None, ...] = (settle_scale * k,) + ((None,) if k in (3, 4) else ())
    return MissionResult(
        seed=9, index=k, vehicles_range=(2, 50), config=config, backend="mock", vehicles=4,
        formations=("row",) * len(settle), wind=False, outcome="aborted" if k == 7 else "completed",
        error=None, min_separation_m=0.5 + 0.01 * k, collision_events=3 if k % 10 == 0 else 0,
        collision_pairs=2 if k % 10 == 0 else 0,
        near_misses=1 if k % 2 == 0 else 0, settle_s=settle, spacing_m=(3.0, 1.5 if k == 3 else 3.0)[: len(settle)],
        sim_s=1.0, wall_s=1.0, cpu_s=1.0,
    )  # fmt: skip


def test_the_table_prints_the_right_percentiles():
    results = [_fabricated("planned", k, 1.0) for k in range(101)]
    results += [_fabricated("paper", k, 2.0) for k in range(101)]
    rows = {}
    for line in format_table(results).splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    # By hand: 101 values 0.50 ... 1.50; numpy's linear percentile of rank q (of 100) is value q exactly.
    assert rows["missions flown"] == ["101", "101"]
    assert rows["aborted missions"] == ["1", "1"]
    assert rows["missions with collisions"] == ["11", "11"]  # k = 0, 10, ..., 100
    assert rows["collision events"] == ["33", "33"]
    assert rows["colliding pairs"] == ["22", "22"]
    assert rows["missions with near misses"] == ["51", "51"]  # even k
    assert rows["near-miss pairs"] == ["51", "51"]
    assert rows["min separation: min (m)"] == ["0.500", "0.500"]
    assert rows["min separation: p1 (m)"] == ["0.510", "0.510"]
    assert rows["min separation: p5 (m)"] == ["0.550", "0.550"]
    assert rows["min separation: p50 (m)"] == ["1.000", "1.000"]
    # Settle times 0 ... 100 s (and twice that for paper): median 50 and 100, p90 90 and 180.
    assert rows["settle time per formation step: median (s)"] == ["50.00", "100.00"]
    assert rows["settle time per formation step: p90 (s)"] == ["90.00", "180.00"]
    assert rows["unsettled formation steps"] == ["2 of 103", "2 of 103"]
    assert rows["of which at a spacing below the repulsion's safe distance"] == ["1", "1"]
    # ratio of the medians; median of the per-step ratios (step k of mission k: k against 2 k, k > 0)
    assert rows["median settle time, planned / paper (mock); median per-step ratio"][0] == "0.50; 0.50"


def test_the_worst_flights_come_first_with_the_command_that_flies_them_again():
    results = [_fabricated("planned", k, 1.0) for k in range(101)]
    text = format_worst(results, 3)
    body = [line for line in text.splitlines() if line.startswith("| 9 |")]
    # Aborted first (7), then the most collision events, the closest first (k = 0, then 10).
    assert [line.split("|")[2].strip() for line in body] == ["7", "0", "10"]
    assert "python -m swarmctl.study.random_missions --seed 9 --vehicles 2..50 --only 7 --configs planned" in text


def test_write_mission_writes_what_the_benchmark_flies(tmp_path, capsys):
    target = tmp_path / "m.yaml"
    assert main(["--seed", "4", "--vehicles", "3..8", "--only", "2", "--write-mission", str(target)]) == 0
    draw = generate(4, 2, (3, 8))
    for config in DEFAULT_CONFIGS:  # planned and paper, unless --configs says otherwise
        path = tmp_path / f"m-{config}.yaml"
        assert path.read_text() == mission_text(draw, config)
        assert load_mission(path).vehicles == draw.vehicles
    assert main(["--seed", "4", "--vehicles", "3..8", "--only", "2", "--configs", "paper",
                 "--write-mission", str(target)]) == 0  # fmt: skip
    assert target.read_text() == mission_text(draw, "paper")
    with pytest.raises(SystemExit):
        main(["--vehicles", "1..5", "--count", "1"])
    with pytest.raises(SystemExit):
        main(["--configs", "planned,nope"])
    with pytest.raises(SystemExit):
        main(["--write-mission", str(target)])  # which mission?


def test_a_long_run_goes_in_chunks_and_their_saved_flights_print_one_table(tmp_path, capsys):
    first, second = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["--vehicles", "2..3", "--count", "1", "--configs", "planned", "--jobs", "1", "--json", str(first)]) == 0
    assert main(["--vehicles", "2..3", "--count", "1", "--first", "1", "--configs", "planned", "--jobs", "1",
                 "--json", str(second)]) == 0
    indices = [json.loads(p.read_text())[0]["index"] for p in (first, second)]
    assert indices == [0, 1]
    capsys.readouterr()
    assert main(["--from", str(first), str(second)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("2 saved flights from 2 file(s)") and "| missions flown | 2 |" in out
    assert main(["--from", str(tmp_path / "missing.json")]) == 2
    assert "--from" in capsys.readouterr().err
