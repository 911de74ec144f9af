"""What a flight leaves behind: its metrics (:mod:`.report`), its log (:mod:`.log`), figures from a log
(:mod:`.plot`) and figures of a preflight prediction (:mod:`.preview`).

The package re-exports the flight metrics, which the fleet, the mission format and the shell import from
``swarmctl.report``.
"""

from swarmctl.report.report import (
    NEAR_MISS_MARGIN_M,
    LoopStats,
    SeparationTracker,
    SettleTracker,
    StepMetrics,
    min_separation,
)

__all__ = [
    "NEAR_MISS_MARGIN_M", "LoopStats", "SeparationTracker", "SettleTracker", "StepMetrics", "min_separation",
]
