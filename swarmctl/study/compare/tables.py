"""The comparison as text: the markdown tables (metrics, gains, conditions) and the check of the issue's claim."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from swarmctl.control.law import CONTROLLER_KINDS, ControllerParams
from swarmctl.study.compare.flights import CONDITIONS, TUNED_GAINS, FlightMetrics

__all__ = ["TABLE_COLUMNS", "ClaimCheck", "check_claim", "format_conditions", "format_gains", "format_table"]

TABLE_COLUMNS = (
    "mission",
    "condition",
    "controller",
    "RMS error after settling (m)",
    "settling time (s)",
    "overshoot (m)",
    "min separation (m)",
    "collisions",
)



def _number(value: float, digits: int, never: str = "never") -> str:
    if math.isinf(value):
        return never
    if math.isnan(value):
        return "-"
    return f"{value:.{digits}f}"


def format_table(results: Sequence[FlightMetrics]) -> str:
    """The results as a markdown table with :data:`TABLE_COLUMNS`."""
    lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * 5) + "|"]
    for r in results:
        cells = [
            r.mission,
            r.condition,
            r.controller if r.outcome == "completed" else f"{r.controller} ({r.outcome})",
            _number(r.rms_error_m, 3),
            _number(r.settle_s, 2),
            _number(r.overshoot_m, 3),
            _number(r.min_separation_m, 2),
            str(r.collisions),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _gain_text(params: object) -> str:
    parts = []
    for f in fields(params):  # type: ignore[arg-type]
        value = getattr(params, f.name)
        shown = "/".join(f"{v:g}" for v in value) if isinstance(value, tuple) else f"{value:g}"
        parts.append(f"{f.name}={shown}")
    return ", ".join(parts)


def format_gains(
    gains: dict[str, ControllerParams] | None = None, controllers: Sequence[str] = CONTROLLER_KINDS
) -> str:
    """A markdown table of the gains each controller flew with."""
    gains = {**TUNED_GAINS, **(gains or {})}
    lines = ["| controller | gains |", "|---|---|"]
    lines += [f"| {kind} | {_gain_text(gains[kind])} |" for kind in controllers]
    return "\n".join(lines)


def format_conditions(conditions: Sequence[str] = tuple(CONDITIONS)) -> str:
    return "\n".join(f"- `{name}`: {CONDITIONS[name].description}" for name in conditions)



@dataclass(frozen=True)
class ClaimCheck:
    """The issue's claim under a constant 1 m/s wind, measured on one mission."""

    mission: str
    adrc_rms_m: float
    p_rms_m: float
    ratio: float
    """P's steady error over ADRC's; the claim asks for >= 3."""
    adrc_settle_s: float
    pid_settle_s: float
    holds: bool

    def text(self) -> str:
        verdict = "holds" if self.holds else "does NOT hold"
        return (
            f"{self.mission}, wind 1 m/s: steady RMS error ADRC {_number(self.adrc_rms_m, 3)} m, "
            f"P {_number(self.p_rms_m, 3)} m (P/ADRC = {_ratio(self.ratio)}, claim >= 3x); settling "
            f"ADRC {_number(self.adrc_settle_s, 2)} s, PID {_number(self.pid_settle_s, 2)} s "
            f"(claim: ADRC no slower) -> {verdict}"
        )


def _ratio(value: float) -> str:
    return "> 1000x" if value > 1000 else f"{value:.1f}x"


def check_claim(results: Sequence[FlightMetrics], condition: str = "wind1") -> list[ClaimCheck]:
    """For each mission flown under ``condition`` with all three controllers: does the claim hold?"""
    checks = []
    for mission in dict.fromkeys(r.mission for r in results):
        by_kind = {r.controller: r for r in results if r.mission == mission and r.condition == condition}
        if not {"adrc", "p", "pid"} <= set(by_kind):
            continue
        adrc, p, pid = by_kind["adrc"], by_kind["p"], by_kind["pid"]
        ratio = p.rms_error_m / adrc.rms_error_m if adrc.rms_error_m > 0 else math.inf
        holds = ratio >= 3.0 and adrc.settle_s <= pid.settle_s
        checks.append(
            ClaimCheck(mission, adrc.rms_error_m, p.rms_error_m, ratio, adrc.settle_s, pid.settle_s, holds)
        )
    return checks
