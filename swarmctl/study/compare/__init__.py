"""``swarmctl compare``: the same missions flown with ADRC, P and PID under wind, gusts and noise.

Every flight is a real mission flight (fleet loop, mock PX4-like vehicles, repulsion) in simulated time at
``--speed max``; only the mission's controller, wind and position noise are replaced (``dataclasses.replace``).
The seed is the mission's own, the same for every controller and condition, so a row differs from another only
by what its columns say.

Conditions (:data:`CONDITIONS`): ``still`` (no wind, no noise); ``wind1`` and ``wind3`` (a constant 1 or 3 m/s
wind towards the east, the direction of the paper's Fig. 9; under 3 m/s every controller's horizontal command
limit is raised from 3 to 5 m/s, because holding station against a 3 m/s drift takes the whole default limit
and leaves no authority to correct anything); ``gusts`` (Ornstein-Uhlenbeck gusts of 0.5 m/s
standard deviation, correlation time 2 s, no mean wind); ``noise`` (position measurement noise of 0.05 m per
axis, no wind).

Metrics, from the vehicles' *true* positions (not the noisy telemetry) during each formation window (from a
``formation`` step until the next step that changes the target, as in the flight summary):

``RMS error``
    the RMS slot error (over vehicles and ticks) in the last :data:`STEADY_S` seconds of each window (the
    second half of a shorter window): the error after settling, the same span for every controller;
``settle``
    from the formation step until the largest slot error last entered the mission's settle tolerance and stayed
    inside it to the end of the window (the largest over the windows); ``never`` if it was outside at the end;
``overshoot``
    the farthest any vehicle went past its slot along its approach direction (metres), for vehicles that had
    to move more than the tolerance;
``min sep`` and ``collisions``
    as the flight summary reports them (all the flight, from telemetry).

Gains (:data:`TUNED_GAINS`): ADRC keeps its defaults; P and PID were tuned by :func:`tune` (``--tune`` reruns
the search) to settle in about the same time as ADRC in still air, on :data:`TUNE_MISSIONS` (the missions without
a repulsion encounter, so that the settling is the controller's own): over the grids :data:`P_GRID` and
:data:`PID_GRID`, among the gains whose still-air settling time is within :data:`TUNE_TOLERANCE` of ADRC's and
whose overshoot stays within the settle tolerance (:data:`TUNE_OVERSHOOT_MAX_M`), the one that rejects a
constant disturbance best (the largest ``kp`` for P; the largest ``ki``, then ``kp``, for PID). Choosing the
strongest admissible gains favours the baselines, which is the fair side to err on.

``python -m swarmctl.study.compare --results docs/`` regenerates ``docs/results.md`` and its figures: this
comparison, the benchmark (``swarmctl bench``), and the fig11/fig12 and Fig. 7-like figures (see
:func:`write_results`).

The package: :mod:`.flights` (conditions, gains, flying and measuring), :mod:`.tables` (the markdown tables, the
claim), :mod:`.tune` (the gain search), :mod:`.plots` (the figures), :mod:`.results` (``docs/results.md``) and
:mod:`.command` (the command line).
"""

from swarmctl.control.law import CONTROLLER_KINDS
from swarmctl.study.compare.command import add_arguments, main, run
from swarmctl.study.compare.flights import (
    CONDITIONS,
    DEFAULT_MISSIONS,
    STEADY_S,
    TUNED_GAINS,
    Condition,
    FlightMetrics,
    _mission_path,
    _window_metrics,
    compare,
    fly_variant,
    variant,
)
from swarmctl.study.compare.plots import plot_comparison
from swarmctl.study.compare.results import write_results
from swarmctl.study.compare.tables import TABLE_COLUMNS, ClaimCheck, check_claim, format_gains, format_table
from swarmctl.study.compare.tune import tune

__all__ = [
    "CONDITIONS",
    "CONTROLLER_KINDS",
    "DEFAULT_MISSIONS",
    "STEADY_S",
    "TABLE_COLUMNS",
    "TUNED_GAINS",
    "ClaimCheck",
    "Condition",
    "FlightMetrics",
    "_mission_path",
    "_window_metrics",
    "add_arguments",
    "check_claim",
    "compare",
    "fly_variant",
    "format_gains",
    "format_table",
    "main",
    "plot_comparison",
    "run",
    "tune",
    "variant",
    "write_results",
]
