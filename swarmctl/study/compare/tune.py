"""The gain search for P and PID (see :mod:`swarmctl.study.compare`, *Gains*) and its table."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from swarmctl.control.baselines import PidParams, PParams
from swarmctl.control.law import ControllerParams
from swarmctl.study.compare.flights import TUNED_GAINS, compare
from swarmctl.study.compare.tables import _number

__all__ = [
    "PID_GRID",
    "P_GRID",
    "TUNE_MISSIONS",
    "TUNE_OVERSHOOT_MAX_M",
    "TUNE_TOLERANCE",
    "TuneRow",
    "format_tuning",
    "tune",
]

TUNE_MISSIONS = ("missions/fig09-row-keeping.yaml", "missions/fig10-triangle-to-wedge.yaml")
"""Still-air tuning flies the missions without a repulsion encounter: the controller's own settling, not its
interplay with the repulsion (which the comparison then shows on fig12)."""
TUNE_TOLERANCE = 0.10
"""Relative settling-time band of the tuning: within 10 % of ADRC's."""
TUNE_OVERSHOOT_MAX_M = 0.3
"""The tuning admits no overshoot beyond the missions' settle tolerance (0.3 m)."""


@dataclass(frozen=True)
class TuneRow:
    kind: str
    params: ControllerParams
    settle_s: float
    overshoot_m: float
    admissible: bool


P_GRID = (0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.5, 3.0)
PID_GRID = tuple(
    (kp, ki, kd) for kp in (1.0, 1.5, 2.0, 2.5) for ki in (0.1, 0.3, 0.6, 1.0) for kd in (0.0, 0.1, 0.2)
)


def _still_air(
    missions: Sequence[str | Path], kind: str, params: ControllerParams, jobs: int
) -> tuple[float, float]:
    results = compare(missions, ["still"], [kind], {kind: params}, jobs=jobs)
    return max(r.settle_s for r in results), max(r.overshoot_m for r in results)


def tune(
    missions: Sequence[str | Path] = TUNE_MISSIONS, jobs: int = 1
) -> tuple[dict[str, ControllerParams], list[TuneRow], float]:
    """The search documented in the module docstring: (chosen gains, every candidate, ADRC's settling time)."""
    adrc_settle, _ = _still_air(missions, "adrc", TUNED_GAINS["adrc"], jobs)
    band = (adrc_settle * (1 - TUNE_TOLERANCE), adrc_settle * (1 + TUNE_TOLERANCE))
    candidates: list[tuple[str, ControllerParams]] = [("p", PParams(kp=kp)) for kp in P_GRID]
    candidates += [("pid", PidParams(kp=kp, ki=ki, kd=kd)) for kp, ki, kd in PID_GRID]
    rows = []
    for kind, params in candidates:
        settle, overshoot = _still_air(missions, kind, params, jobs)
        ok = band[0] <= settle <= band[1] and overshoot <= TUNE_OVERSHOOT_MAX_M
        rows.append(TuneRow(kind, params, settle, overshoot, ok))
    chosen: dict[str, ControllerParams] = {"adrc": TUNED_GAINS["adrc"]}
    for kind, key in (("p", lambda p: (p.kp,)), ("pid", lambda p: (p.ki, p.kp, -p.kd))):
        admissible = [r for r in rows if r.kind == kind and r.admissible]
        if admissible:
            chosen[kind] = max(admissible, key=lambda r: key(r.params)).params
        else:  # nothing admissible: the closest settling time, then the smallest overshoot
            closest = min(
                (r for r in rows if r.kind == kind),
                key=lambda r: (abs(r.settle_s - adrc_settle), r.overshoot_m),
            )
            chosen[kind] = closest.params
    return chosen, rows, adrc_settle


def format_tuning(rows: Sequence[TuneRow], adrc_settle: float) -> str:
    lines = [
        f"ADRC (defaults) settles in {adrc_settle:.2f} s in still air; band +-{100 * TUNE_TOLERANCE:.0f} %.",
        "",
        "| controller | gains | settling time (s) | overshoot (m) | admissible |",
        "|---|---|---:|---:|---|",
    ]
    for r in rows:
        p = r.params
        if isinstance(p, PParams):
            gains = f"kp={p.kp:g}"
        else:
            assert isinstance(p, PidParams)  # the search tunes P and PID only
            gains = f"kp={p.kp:g}, ki={p.ki:g}, kd={p.kd:g}"
        lines.append(
            f"| {r.kind} | {gains} | {_number(r.settle_s, 2)} | {r.overshoot_m:.3f} "
            f"| {'yes' if r.admissible else 'no'} |"
        )
    return "\n".join(lines)
