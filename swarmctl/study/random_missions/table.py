"""The benchmark's table (:data:`TABLE_ROWS`, per configuration) and its list of the worst flights."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from swarmctl.study.random_missions.fly import MissionResult
from swarmctl.study.random_missions.generate import TIGHT_SPACING_M

__all__ = ["TABLE_ROWS", "format_table", "format_worst", "summarise"]

TABLE_ROWS = (
    "missions flown",
    "aborted missions",
    "missions with collisions",
    "collision events",
    "colliding pairs",
    "missions with near misses",
    "near-miss pairs",
    "min separation: min (m)",
    "min separation: p1 (m)",
    "min separation: p5 (m)",
    "min separation: p50 (m)",
    "settle time per formation step: median (s)",
    "settle time per formation step: p90 (s)",
    "unsettled formation steps",
    "of which at a spacing below the repulsion's safe distance",
)
"""The rows of :func:`format_table`, one column per configuration and backend."""


def _number(value: float | None, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _percentile(values: Sequence[float], q: float) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.percentile(finite, q)) if finite else None


def summarise(results: Sequence[MissionResult]) -> dict[str, Any]:
    """The table's figures for one group of flights (one configuration on one backend)."""
    seps = [r.min_separation_m for r in results]
    settled = [s for r in results for s in r.settle_s if s is not None]
    return {
        "missions": len(results),
        "aborted": sum(r.aborted for r in results),
        "missions_with_collisions": sum(r.collision_events > 0 for r in results),
        "collision_events": sum(r.collision_events for r in results),
        "collision_pairs": sum(r.collision_pairs for r in results),
        "missions_with_near_misses": sum(r.near_misses > 0 for r in results),
        "near_miss_pairs": sum(r.near_misses for r in results),
        "min_separation_m": {f"p{q}" if q else "min": _percentile(seps, q) for q in (0, 1, 5, 50)},
        "settle_median_s": _percentile(settled, 50),
        "settle_p90_s": _percentile(settled, 90),
        "settled_steps": len(settled),
        "unsettled_steps": sum(r.unsettled for r in results),
        "unsettled_tight_steps": sum(
            s is None and d < TIGHT_SPACING_M for r in results for s, d in zip(r.settle_s, r.spacing_m)
        ),
    }


def _groups(results: Sequence[MissionResult]) -> dict[tuple[str, str], list[MissionResult]]:
    groups: dict[tuple[str, str], list[MissionResult]] = {}
    for r in results:
        groups.setdefault((r.config, r.backend), []).append(r)
    return groups


def _column(f: dict[str, Any]) -> list[str]:
    sep = f["min_separation_m"]
    return [
        str(f["missions"]), str(f["aborted"]), str(f["missions_with_collisions"]), str(f["collision_events"]),
        str(f["collision_pairs"]), str(f["missions_with_near_misses"]), str(f["near_miss_pairs"]),
        *(_number(sep[q], 3) for q in ("min", "p1", "p5", "p50")),
        _number(f["settle_median_s"], 2), _number(f["settle_p90_s"], 2),
        f"{f['unsettled_steps']} of {f['unsettled_steps'] + f['settled_steps']}",
        str(f["unsettled_tight_steps"]),
    ]  # fmt: skip


def _per_step_ratio(results: Sequence[MissionResult], backend: str, other: str) -> float | None:
    """The median over formation steps settled under both ``planned`` and ``other`` of their settle-time ratio
    (the same step of the same mission)."""
    def mission(r: MissionResult) -> tuple[object, ...]:
        return (r.seed, tuple(r.vehicles_range), r.index)

    baseline = {mission(r): r for r in results if r.backend == backend and r.config == other}
    ratios = [
        a / b
        for r in results if r.backend == backend and r.config == "planned" and mission(r) in baseline
        for a, b in zip(r.settle_s, baseline[mission(r)].settle_s)
        if a is not None and b is not None and b > 0
    ]  # fmt: skip
    return float(np.median(ratios)) if ratios else None


def format_table(results: Sequence[MissionResult]) -> str:
    """A markdown table: :data:`TABLE_ROWS`, one column per configuration and backend (as first flown),
    and per backend and baseline flown the ratio of the median settle times, planned / baseline, and the median of
    the per-step ratios."""
    figures = {key: summarise(rows) for key, rows in _groups(results).items()}
    columns = {key: _column(f) for key, f in figures.items()}
    lines = [
        "| | " + " | ".join(f"{config} ({backend})" for config, backend in figures) + " |",
        "|---|" + "---:|" * len(figures),
    ]
    lines += [
        f"| {row} | " + " | ".join(column[k] for column in columns.values()) + " |"
        for k, row in enumerate(TABLE_ROWS)
    ]
    for backend in dict.fromkeys(b for _, b in figures):
        planned = figures.get(("planned", backend))
        for other in ("paper", "unplanned"):
            baseline = figures.get((other, backend))
            if planned is None or baseline is None:
                continue
            a, b = planned["settle_median_s"], baseline["settle_median_s"]
            ratio = "-" if a is None or not b else f"{a / b:.2f}"
            per_step = _per_step_ratio(results, backend, other)
            lines.append(
                f"| median settle time, planned / {other} ({backend}); median per-step ratio | {ratio}; "
                f"{'-' if per_step is None else f'{per_step:.2f}'} |" + " |" * (len(figures) - 1)
            )
    return "\n".join(lines)


def _badness(r: MissionResult) -> tuple[float, ...]:
    sep = r.min_separation_m if math.isfinite(r.min_separation_m) else math.inf
    return (-float(r.aborted), -r.collision_pairs, -r.collision_events, sep, -r.unsettled, -r.near_misses)


def format_worst(results: Sequence[MissionResult], k: int) -> str:
    """The ``k`` worst flights (aborted first, then the most colliding pairs, collision events, the closest
    approach), each with the command that flies it again."""
    worst = sorted(results, key=_badness)[:k]
    header = "seed | index | config | backend | N | outcome | min sep (m) | colliding pairs (events)"
    lines = [
        f"| {header} | near-miss pairs | unsettled | formations |",
        "|---:|---:|---|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in worst:
        outcome = r.outcome if not r.error else f"{r.outcome}: {r.error}"
        lines.append(
            f"| {r.seed} | {r.index} | {r.config} | {r.backend} | {r.vehicles} | {outcome} "
            f"| {_number(r.min_separation_m, 3)} | {r.collision_pairs} ({r.collision_events}) "
            f"| {r.near_misses} "
            f"| {r.unsettled} of {len(r.settle_s)} | {', '.join(r.formations)} |"
        )
    lines.append("")
    lines += [f"    {command}" for command in dict.fromkeys(r.reproduce() for r in worst)]
    return "\n".join(lines)
