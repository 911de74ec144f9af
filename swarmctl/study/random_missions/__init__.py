"""A benchmark of seeded random missions: how often formation transitions collide, and how long they take.

``python -m swarmctl.study.random_missions [--count 40] [--vehicles 2..50] [--seed 1] [--jobs 2]
[--configs planned,paper] [--json FILE] [--worst K] [--only INDEX] [--write-mission FILE] [--mavsdk K]``

Mission ``INDEX`` of seed ``S`` is drawn by :func:`generate` from ``numpy.random.default_rng((S, INDEX))``
alone, so any one of them can be flown again without the others (``--only INDEX``) or written out as YAML
(``--write-mission FILE``) and flown with ``swarmctl fly``. Every mission is YAML text read by
:func:`swarmctl.mission.parse_mission`, so it passes the same validation as a mission file. A mission draws:

- N vehicles from the range given (the generator allows 2 ... 100);
- a spawn layout (grid, row or column) with a spacing from 2 m (:data:`SPAWN_FLOOR_M`: the takeoff is PX4's
  own, before any formation control) to 5 m;
- 2 to 4 formation steps: any named shape (:data:`swarmctl.control.formation.SHAPES`) or custom slots
  (``slots`` or ``polar``: a jittered grid, no two slots closer than the spacing), a spacing from the collision
  distance + 0.5 m (:data:`SPACING_FLOOR_M`, the closest ``avoidance: planned`` allows) to 5 m, a heading (a multiple of 45 degrees or any whole degree), and the assignment
  left to the default (half the steps), ``fixed`` or ``optimal``; each followed by ``hold: {until: settled}`` with a timeout from the distance to fly, and
  sometimes by a short move of the leader (below the controller's command limit) and another settled hold;
- on some missions a steady wind, on some of those gusts too;
- then ``land``.

Each mission flies on the mock backend at ``--speed max`` (simulated time) under each configuration asked for:

``planned``
    the mission as drawn, every default kept (``avoidance`` defaults to ``planned``);
``paper``
    the baseline, today's unplanned optimal assignment: ``avoidance: paper`` and ``assignment: optimal`` on
    every formation step, repulsion at its default.

The table (:data:`TABLE_ROWS`) gives, per configuration: missions flown and aborted; collisions (missions with
any, the summary's events, and the distinct pairs that collided: a pair hovering about the collision distance
makes an event each time it comes back in); near misses (missions with any, and the distinct pairs that came
closer than the collision distance plus :data:`NEAR_MISS_MARGIN_M`, collided or not; the flight summary's
``near_misses`` when it has one, else counted here on the positions the fleet sees in formation flight, so
neighbours in a formation tighter than that count too); the minimum separation of the missions (min, p1, p5,
p50); the settle time of the formation steps (median, p90 over those that settled), the steps that never
settled, and how many of those were tighter than the repulsion's safe distance (the default repulsion pushes
such neighbours off their slots); and the ratio of the median settle times, planned / paper. ``--worst K``
lists the K worst flights with the command that flies each again. ``--mavsdk K`` flies missions 0 .. K-1 drawn
with 4 to 10 vehicles over MAVSDK against ``swarmctl sim`` in real time, and the same missions on the mock.

A benchmark, not a test: nothing here fails because a number is bad.

from __future__ import annotations

The package: :mod:`.generate` (the draw and its YAML), :mod:`.fly` (flying and measuring, mock and MAVSDK),
:mod:`.table` (the table and the worst flights) and :mod:`.command` (the command line).
"""

from swarmctl.study.random_missions.command import main
from swarmctl.study.random_missions.fly import (
    MissionResult,
    _near_miss_count,
    _pairs,
    fly_mavsdk,
    fly_mission_text,
    run_benchmark,
)
from swarmctl.study.random_missions.generate import (
    COLLISION_DISTANCE_M,
    CONFIGS,
    DEFAULT_CONFIGS,
    NEAR_MISS_MARGIN_M,
    FormationDraw,
    MissionDraw,
    generate,
    mission_text,
    random_mission,
)
from swarmctl.study.random_missions.table import TABLE_ROWS, format_table, format_worst, summarise

__all__ = [
    "COLLISION_DISTANCE_M",
    "CONFIGS",
    "DEFAULT_CONFIGS",
    "NEAR_MISS_MARGIN_M",
    "TABLE_ROWS",
    "FormationDraw",
    "MissionDraw",
    "MissionResult",
    "_near_miss_count",
    "_pairs",
    "fly_mavsdk",
    "fly_mission_text",
    "format_table",
    "format_worst",
    "generate",
    "main",
    "mission_text",
    "random_mission",
    "run_benchmark",
    "summarise",
]
