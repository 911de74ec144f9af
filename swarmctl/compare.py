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

``python -m swarmctl.compare --results docs/`` regenerates ``docs/results.md`` and its figures: this comparison,
the benchmark (``swarmctl bench``), and the fig11/fig12 and Fig. 7-like figures (see :func:`write_results`).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import platform
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmctl import clock
from swarmctl.control.adrc import AdrcParams
from swarmctl.control.baselines import PidParams, PParams
from swarmctl.control.dynamics import WindParams
from swarmctl.errors import ConfigError

if TYPE_CHECKING:
    from swarmctl.mission import Mission

__all__ = [
    "CONDITIONS",
    "DEFAULT_MISSIONS",
    "STEADY_S",
    "TABLE_COLUMNS",
    "TUNED_GAINS",
    "Condition",
    "FlightMetrics",
    "add_arguments",
    "compare",
    "fly_variant",
    "format_gains",
    "format_table",
    "main",
    "run",
    "tune",
    "write_results",
]

# The mission loader and the control law (scipy's KD-tree) load only when something flies, so that building the
# command line stays fast. These are swarmctl.control.law's CONTROLLER_KINDS and ControllerParams.
CONTROLLER_KINDS = ("adrc", "p", "pid")
ControllerParams = AdrcParams | PParams | PidParams


def load_mission(path: str | Path) -> Mission:
    from swarmctl.mission import load_mission as load

    return load(path)


def shipped(name: str | Path) -> Path:
    """A shipped mission by its file name (or ``missions/<name>``): from a checkout or an installed wheel."""
    from swarmctl.mission import shipped_missions_dir

    return shipped_missions_dir() / Path(name).name


DEFAULT_MISSIONS = (
    "missions/fig09-row-keeping.yaml",
    "missions/fig10-triangle-to-wedge.yaml",
    "missions/fig12-wedge-to-column-repulsion.yaml",
)
TUNE_MISSIONS = ("missions/fig09-row-keeping.yaml", "missions/fig10-triangle-to-wedge.yaml")
"""Still-air tuning flies the missions without a repulsion encounter: the controller's own settling, not its
interplay with the repulsion (which the comparison then shows on fig12)."""
STEADY_S = 10.0
TUNE_TOLERANCE = 0.10
"""Relative settling-time band of the tuning: within 10 % of ADRC's."""
TUNE_OVERSHOOT_MAX_M = 0.3
"""The tuning admits no overshoot beyond the missions' settle tolerance (0.3 m)."""


@dataclass(frozen=True)
class Condition:
    """What the air and the sensors do in one column of the comparison."""

    name: str
    description: str
    wind: WindParams
    position_noise_std_m: float = 0.0
    u_max_xy: float | None = None
    """When set, every controller's horizontal command limit (m/s) in this condition."""


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition("still", "no wind, no noise", WindParams()),
        Condition("wind1", "constant 1 m/s wind towards the east", WindParams(mean=(0.0, 1.0, 0.0))),
        Condition(
            "wind3",
            "constant 3 m/s wind towards the east; command limit 5 m/s for every controller",
            WindParams(mean=(0.0, 3.0, 0.0)),
            u_max_xy=5.0,
        ),
        Condition(
            "gusts", "gusts: 0.5 m/s std, tau 2 s, no mean wind", WindParams(gust_std=0.5, gust_tau_s=2.0)
        ),
        Condition("noise", "position noise 0.05 m per axis, no wind", WindParams(), 0.05),
    )
}

# Chosen by `python -m swarmctl.compare --tune` (the search and its table are in docs/results.md).
TUNED_GAINS: dict[str, ControllerParams] = {
    "adrc": AdrcParams(),
    "p": PParams(kp=1.0),
    "pid": PidParams(kp=2.0, ki=0.1, kd=0.2),
}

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


@dataclass(frozen=True)
class FlightMetrics:
    """The measured outcome of one flight of one mission variant."""

    mission: str
    condition: str
    controller: str
    outcome: str
    rms_error_m: float
    settle_s: float
    """inf when some formation never settled within its window."""
    overshoot_m: float
    min_separation_m: float
    collisions: int
    sim_s: float
    wall_s: float
    series_t: tuple[float, ...] = ()
    """Time (s from the mission start) and the largest true slot error, for the comparison figures."""
    series_error: tuple[float, ...] = ()


# --------------------------------------------------------------------------------------------------- flying


def variant(mission: Mission, kind: str, params: ControllerParams, condition: Condition) -> Mission:
    """``mission`` with the controller, the wind and the position noise replaced."""
    if kind not in CONTROLLER_KINDS:
        raise ConfigError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    if condition.u_max_xy is not None:
        params = replace(params, u_max_xy=condition.u_max_xy)
    return replace(
        mission,
        controller_kind=kind,
        controller_params=params,
        wind=condition.wind,
        position_noise_std_m=condition.position_noise_std_m,
    )


@dataclass
class _Recorder:
    """Fleet observer: true positions (read from the mock physics) and desired slots at every tick."""

    swarm: Any
    t: list[float]
    true: list[np.ndarray]
    desired: list[np.ndarray]

    def __call__(self, t: float, positions: np.ndarray, desired: np.ndarray) -> None:
        self.t.append(t)
        self.true.append(self.swarm.dynamics.position.copy())
        self.desired.append(np.array(desired, dtype=float, copy=True))


async def _fly(mission: Mission, log_dir: Path | None) -> tuple[dict[str, Any], _Recorder, float]:
    from swarmctl.log import FlightLog
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
    from swarmctl.vehicles.mock import mock_swarm_for

    async with mock_swarm_for(mission) as swarm:
        log = FlightLog(log_dir, [v.name for v in swarm.vehicles])
        try:
            fleet = build_fleet(mission, swarm.vehicles, log)
            run = MissionRun(mission, fleet, "mock")
            recorder = _Recorder(swarm, [], [], [])
            fleet.observers.append(recorder)
            await fly_mission(run, handle_signals=False)
        finally:
            log.close()
        return run.summary(), recorder, run.t0


def fly_variant(
    mission: Mission,
    kind: str,
    params: ControllerParams,
    condition: Condition,
    log_dir: Path | str | None = None,
) -> FlightMetrics:
    """Fly ``mission`` on the mock swarm at --speed max with this controller and condition, and measure it."""
    flown = variant(mission, kind, params, condition)
    directory = None if log_dir is None else Path(log_dir)
    started = time.perf_counter()
    summary, recorder, t0 = clock.run(_fly(flown, directory), math.inf)
    wall = time.perf_counter() - started
    if directory is not None:
        from swarmctl.plot import write_mission_info

        write_mission_info(directory, flown)
        (directory / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    t = np.asarray(recorder.t) - t0
    true = np.asarray(recorder.true).reshape(len(t), mission.vehicles, 3)
    desired = np.asarray(recorder.desired).reshape(len(t), mission.vehicles, 3)
    windows = _formation_windows(summary)
    rms, settle, overshoot = _window_metrics(t, true, desired, windows, mission.settle_tolerance_m)
    # The figures stop where the landing starts: after that the slot error only measures the descent.
    land = next((float(s["t_start_s"]) for s in summary["steps"] if s["kind"] == "land"), math.inf)
    shown = t < land
    error = np.linalg.norm(true[shown] - desired[shown], axis=2).max(axis=1)
    sep = summary.get("min_separation_m")
    return FlightMetrics(
        mission=mission.name,
        condition=condition.name,
        controller=kind,
        outcome=str(summary["outcome"]),
        rms_error_m=rms,
        settle_s=settle,
        overshoot_m=overshoot,
        min_separation_m=math.nan if sep is None else float(sep),
        collisions=int(summary["collisions"]),
        sim_s=float(summary["duration_s"]),
        wall_s=round(wall, 3),
        series_t=tuple(np.round(t[shown], 3).tolist()),
        series_error=tuple(np.round(error, 4).tolist()),
    )


def _formation_windows(summary: dict[str, Any]) -> list[tuple[float, float]]:
    """(start, end) of every formation step: until the next step that changes the target."""
    steps = summary["steps"]
    windows = []
    for k, step in enumerate(steps):
        if step["kind"] != "formation":
            continue
        end = next(
            (
                s["t_start_s"]
                for s in steps[k + 1 :]
                if s["kind"] in ("formation", "move", "altitude", "land")
            ),
            summary["duration_s"],
        )
        windows.append((float(step["t_start_s"]), float(end)))
    return windows


def _window_metrics(
    t: np.ndarray,
    true: np.ndarray,
    desired: np.ndarray,
    windows: list[tuple[float, float]],
    tolerance_m: float,
) -> tuple[float, float, float]:
    """(steady RMS error, settling time, overshoot) over the formation windows; see the module docstring."""
    squares: list[np.ndarray] = []
    settle = 0.0
    overshoot = 0.0
    for start, end in windows:
        inside = (t >= start - 1e-9) & (t < end - 1e-9)
        if inside.sum() < 2:
            continue
        tw, pw, dw = t[inside], true[inside], desired[inside]
        delta = dw - pw
        error = np.linalg.norm(delta, axis=2)
        steady_from = end - min(STEADY_S, (end - start) / 2.0)
        squares.append(error[tw >= steady_from - 1e-9].ravel() ** 2)
        outside = error.max(axis=1) > tolerance_m
        if outside[-1]:
            settle = math.inf
        elif outside.any():
            last = int(np.flatnonzero(outside)[-1])
            settle = max(settle, float(tw[last + 1] - start))
        # Approach direction of each vehicle: from where it was when the window began to its slot.
        approach = delta[0]
        distance = np.linalg.norm(approach, axis=1)
        moved = distance > tolerance_m
        if moved.any():
            unit = approach[moved] / distance[moved, None]
            past = -np.einsum("tij,ij->ti", delta[:, moved], unit)
            overshoot = max(overshoot, float(past.max()))
    rms = float(np.sqrt(np.mean(np.concatenate(squares)))) if squares else math.nan
    return rms, settle, overshoot


# --------------------------------------------------------------------------------------------------- the table


def _fly_job(job: tuple[str, str, ControllerParams, str, str | None]) -> FlightMetrics:
    path, kind, params, condition, log_dir = job
    return fly_variant(load_mission(path), kind, params, CONDITIONS[condition], log_dir)


def compare(
    missions: Sequence[str | Path] = DEFAULT_MISSIONS,
    conditions: Sequence[str] = tuple(CONDITIONS),
    controllers: Sequence[str] = CONTROLLER_KINDS,
    gains: dict[str, ControllerParams] | None = None,
    log_root: Path | str | None = None,
    jobs: int = 1,
) -> list[FlightMetrics]:
    """Fly every mission x condition x controller; ``log_root`` keeps each flight's log (for the figures)."""
    gains = {**TUNED_GAINS, **(gains or {})}
    for name in conditions:
        if name not in CONDITIONS:
            raise ConfigError(f"condition {name!r} is not known; allowed: {', '.join(CONDITIONS)}")
    for kind in controllers:
        if kind not in CONTROLLER_KINDS:
            raise ConfigError(f"controller {kind!r} is not known; allowed: {', '.join(CONTROLLER_KINDS)}")
    paths = [str(_mission_path(m)) for m in missions]
    names = {p: load_mission(p).name for p in paths}  # validates every mission before anything flies
    work = []
    for path in paths:
        for condition in conditions:
            for kind in controllers:
                log_dir = None if log_root is None else str(Path(log_root) / names[path] / condition / kind)
                work.append((path, kind, gains[kind], condition, log_dir))
    if jobs <= 1:
        return [_fly_job(job) for job in work]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(_fly_job, work))


def _mission_path(mission: str | Path) -> Path:
    path = Path(mission)
    if not path.is_file() and path.parts[:1] == ("missions",) and len(path.parts) == 2:
        path = shipped(path)
    return path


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


# --------------------------------------------------------------------------------------------------- the claim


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


# --------------------------------------------------------------------------------------------------- tuning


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


# --------------------------------------------------------------------------------------------------- figures


def plot_comparison(results: Sequence[FlightMetrics], out: Path | str) -> list[Path]:
    """Per mission, the largest true slot error over time, one panel per condition, one line per controller."""
    from matplotlib.figure import Figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    colors = {"adrc": "tab:red", "p": "tab:blue", "pid": "tab:green"}
    written = []
    for mission in dict.fromkeys(r.mission for r in results):
        rows = [r for r in results if r.mission == mission]
        conditions = list(dict.fromkeys(r.condition for r in rows))
        fig = Figure(figsize=(10.0, 2.3 * len(conditions) + 0.6), layout="constrained")
        axes = fig.subplots(len(conditions), 1, sharex=True, squeeze=False)[:, 0]
        for ax, condition in zip(axes, conditions):
            for r in (r for r in rows if r.condition == condition):
                ax.plot(
                    r.series_t,
                    np.maximum(r.series_error, 1e-3),
                    lw=1.2,
                    color=colors.get(r.controller),
                    label=r.controller,
                )
            ax.set_ylabel("max slot\nerror (m)")
            ax.set_title(CONDITIONS[condition].description, fontsize=9)
            ax.set_yscale("log")
            ax.set_ylim(1e-3, None)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(
            f"{mission}: largest slot error with ADRC, P and PID (true positions, until the landing)"
        )
        for fmt in ("png", "svg"):
            path = out / f"compare-{mission}.{fmt}"
            fig.savefig(path, format=fmt)
            written.append(path)
    return written


# --------------------------------------------------------------------------------------------------- results.md


def _machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return (
        f"{cpu}, {os.cpu_count()} logical CPUs; {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )


def write_results(docs: Path | str, quick_bench: bool = False, jobs: int = 2) -> Path:
    """Regenerate ``docs/results.md`` and ``docs/figures/``: comparison, benchmark, the paper's figures."""
    import shutil
    import tempfile

    from swarmctl.plot import plot_log

    docs = Path(docs)
    figures = docs / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="swarmctl-results-") as tmp:
        logs = Path(tmp)
        results = compare(DEFAULT_MISSIONS, log_root=logs / "compare", jobs=jobs)
        compare_s = time.perf_counter() - started
        plot_comparison(results, figures)
        # The wind case of Fig. 9 with ADRC: the ESO's estimate against the injected wind.
        wind_log = logs / "compare" / "fig09-row-keeping" / "wind1" / "adrc"
        _copy_figures(
            plot_log(wind_log, logs / "fig09-wind1", kinds=("disturbance", "vehicle")).files,
            figures,
            "fig09-wind1-adrc-",
        )
        # The paper's wedge -> column pair, and a Fig. 7-like per-axis plot of the colliding vehicle.
        reports = {}
        for stem in ("fig11-wedge-to-column", "fig12-wedge-to-column-repulsion"):
            mission = load_mission(shipped(f"{stem}.yaml"))
            fly_variant(mission, "adrc", TUNED_GAINS["adrc"], CONDITIONS["still"], logs / stem)
            reports[stem] = plot_log(logs / stem, logs / f"{stem}-figures")
            _copy_figures(reports[stem].files, figures, f"{stem.split('-')[0]}-")
        tuning_text = _tuning_section(jobs)
        extra = _extra_measurements()
    bench_text, bench_s = _bench(quick_bench, docs / "bench.json")
    checks = check_claim(results)
    text = _results_markdown(
        results, checks, reports, bench_text, tuning_text, compare_s, bench_s, quick_bench, extra
    )
    path = docs / "results.md"
    from swarmctl.fidelity import RESULTS_BEGIN, RESULTS_END

    # The section of real PX4 flights comes from `python -m swarmctl.fidelity`: keep it.
    old = path.read_text() if path.exists() else ""
    if RESULTS_BEGIN in old and RESULTS_END in old:
        kept = RESULTS_BEGIN + old.split(RESULTS_BEGIN, 1)[1].split(RESULTS_END, 1)[0] + RESULTS_END
        text = text.rstrip("\n") + "\n\n" + kept + "\n"
    path.write_text(text)
    shutil.rmtree(logs, ignore_errors=True)
    return path


def _extra_measurements() -> dict[str, Any]:
    """Flights the discussion quotes: wind3 at the default limit; PID without back-calculation."""
    fig09 = load_mission(shipped(DEFAULT_MISSIONS[0]))
    fig12 = load_mission(shipped(DEFAULT_MISSIONS[2]))
    wind3_default = replace(CONDITIONS["wind3"], name="wind3-limit3", u_max_xy=None)
    limited = [fly_variant(fig09, kind, TUNED_GAINS[kind], wind3_default) for kind in CONTROLLER_KINDS]
    pid = TUNED_GAINS["pid"]
    assert isinstance(pid, PidParams)
    slow_tracking = replace(pid, tracking_time_s=100.0)
    pid_no_backcalc = fly_variant(fig12, "pid", slow_tracking, CONDITIONS["still"])
    return {"wind3_limit3": limited, "pid_no_backcalc": pid_no_backcalc}


def _copy_figures(files: Sequence[Path], target: Path, prefix: str) -> None:
    import shutil

    for f in files:
        shutil.copyfile(f, target / f"{prefix}{f.name}")


def _tuning_section(jobs: int) -> str:
    chosen, rows, adrc_settle = tune(TUNE_MISSIONS, jobs=jobs)
    agree = all(chosen[k] == TUNED_GAINS[k] for k in chosen)
    verdict = (
        "The search chose the gains the comparison flies (`TUNED_GAINS` in `swarmctl/compare.py`)."
        if agree
        else "NOTE: the search now chooses other gains than `TUNED_GAINS` in `swarmctl/compare.py`, which the "
        "comparison above flew; update them:\n\n" + format_gains(chosen)
    )
    missions = ", ".join(Path(m).stem for m in TUNE_MISSIONS)
    return (
        f"Still-air flights of {missions} (no repulsion encounter), settling time and overshoot the largest over "
        f"both. Admissible: settling within +-{100 * TUNE_TOLERANCE:.0f} % of ADRC's and overshoot at most "
        f"{TUNE_OVERSHOOT_MAX_M:g} m (the settle tolerance); chosen: the strongest disturbance rejection among "
        f"them (largest kp for P; largest ki, then kp, for PID). {verdict}\n\n{format_tuning(rows, adrc_settle)}"
    )


def _bench(quick: bool, json_path: Path) -> tuple[str, float]:
    from swarmctl import bench

    buffer = io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(buffer):
        bench.main(json_path=str(json_path), quick=quick)
    return buffer.getvalue().rstrip(), time.perf_counter() - started


def _results_markdown(
    results: Sequence[FlightMetrics],
    checks: Sequence[ClaimCheck],
    reports: dict[str, Any],
    bench_text: str,
    tuning_text: str,
    compare_s: float,
    bench_s: float,
    quick_bench: bool,
    extra: dict[str, Any],
) -> str:
    fig11, fig12 = reports["fig11-wedge-to-column"], reports["fig12-wedge-to-column-repulsion"]
    claim = "\n".join(f"- {c.text()}" for c in checks)
    reading = _reading(results, extra)
    return f"""# Results

Regenerate everything on this page (tables and figures) with one command from the repository root:

```
python -m swarmctl.compare --results docs/
```

(`--quick-bench` runs `swarmctl bench --quick` instead of the full benchmark). Machine: {_machine()}.
The comparison flew {len(results)} flights in {compare_s:.0f} s of wall time; the benchmark took {bench_s:.0f} s.

## ADRC against P and PID

The same missions, flown on the mock backend (PX4-like point-mass vehicles, fleet loop at 20 Hz, repulsion as in
the mission) at `--speed max`, with each mission's own seed. Conditions:

{format_conditions()}

Gains:

{format_gains()}

{format_table(results)}

Metrics are computed from the vehicles' true positions in each formation window (from the `formation` step to
the next step that changes the target): *RMS error after settling* over the last {STEADY_S:g} s of each window;
*settling time* from the formation step until the largest slot error stays within the mission's settle
tolerance (0.3 m); *overshoot* the farthest a vehicle went past its slot along its approach direction; *min
separation* and *collisions* as the flight summary reports them. See `swarmctl/compare.py`.

![comparison, fig09](figures/compare-fig09-row-keeping.png)

![comparison, fig12](figures/compare-fig12-wedge-to-column-repulsion.png)

### The claim under a constant 1 m/s wind

The issue asks: ADRC's steady formation error at least 3x smaller than P's, and ADRC settling no slower than
PID.

{claim}

{_claim_discussion(results, checks)}

### Reading the table

{reading}

The ESO's disturbance estimate of every vehicle against the injected wind (fig09, 1 m/s east, ADRC), and the
response of one vehicle:

![disturbance estimate](figures/fig09-wind1-adrc-disturbance.png)

![fig09 in wind, one vehicle](figures/fig09-wind1-adrc-vehicle-uav1.png)

### Tuning P and PID

{tuning_text}

## The paper's wedge -> column pair (Figs. 11 and 12)

Without repulsion two vehicles meet ({len(fig11.collisions)} collision marked:
{_markers_text(fig11.collisions)});
with repulsion none do ({len(fig12.collisions)} marked).

![fig11 trajectories](figures/fig11-trajectories.png)

![fig12 trajectories](figures/fig12-trajectories.png)

Formation error and minimum separation of both flights, with the mission steps shaded:

![fig11 formation](figures/fig11-formation.png)

![fig12 formation](figures/fig12-formation.png)

A Fig. 7-like view: position, desired position and velocity command of uav1 during the fig11 flight:

![fig11 uav1](figures/fig11-vehicle-uav1.png)

## Benchmark

`swarmctl bench{" --quick" if quick_bench else ""}` on the machine above (figures also in `docs/bench.json`):

```
{bench_text}
```

The real-time loop figures (period p99, overruns) depend on what else runs on the machine: on a shared 2-core
machine the event loop is sometimes scheduled late by tens of milliseconds, while the control tick's own compute
time stays in the low milliseconds (the `compute p99` column). Over MAVSDK the simulator runs in its own process
on the same two cores, and MAVSDK's own threads hand every message to the event loop, so the loop there shares
the CPU with both.
"""


def _markers_text(markers: Sequence[Any]) -> str:
    return (
        ", ".join(f"{'-'.join(m.vehicles)} at {m.distance_m:.2f} m, t = {m.t_s:.1f} s" for m in markers)
        or "none"
    )


def _claim_discussion(results: Sequence[FlightMetrics], checks: Sequence[ClaimCheck]) -> str:
    if not checks:
        return ""
    if all(c.holds for c in checks):
        return "The measurement agrees with the claim on every mission compared."
    failed = ", ".join(c.mission for c in checks if not c.holds)
    return f"The claim does NOT hold on: {failed}. The table is the measurement; see *Reading the table*."


def _pick(results: Sequence[FlightMetrics], mission: str, condition: str, controller: str) -> FlightMetrics:
    return next(
        r for r in results if r.mission == mission and r.condition == condition and r.controller == controller
    )


def _reading(results: Sequence[FlightMetrics], extra: dict[str, Any]) -> str:
    """What the numbers mean; every figure quoted is read from this run."""
    m09, m12 = "fig09-row-keeping", "fig12-wedge-to-column-repulsion"
    p, pid, adrc = TUNED_GAINS["p"], TUNED_GAINS["pid"], TUNED_GAINS["adrc"]
    assert isinstance(p, PParams) and isinstance(pid, PidParams) and isinstance(adrc, AdrcParams)
    kp = p.kp
    assert not isinstance(kp, tuple)  # the text is written for one gain shared by the axes

    def rms(m: str, c: str, k: str) -> str:
        return _number(_pick(results, m, c, k).rms_error_m, 3)

    def settle(m: str, c: str, k: str) -> str:
        return _number(_pick(results, m, c, k).settle_s, 2)

    limited = ", ".join(f"{r.controller} {_number(r.rms_error_m, 2)} m" for r in extra["wind3_limit3"])
    no_backcalc = extra["pid_no_backcalc"]
    gust_sep = min(r.min_separation_m for r in results if r.condition == "gusts")
    return f"""\
- **Constant wind.** A P controller cannot remove a constant drift d: it settles where kp times the error cancels
  it, at d/kp = {1 / kp:.3f} m for 1 m/s (measured: {rms(m09, "wind1", "p")} m on fig09) and {3 / kp:.3f} m for
  3 m/s ({rms(m09, "wind3", "p")} m), so it never enters the 0.3 m tolerance. ADRC's observer estimates the wind
  (see the disturbance figure: the estimate settles on the injected 1 m/s) and cancels it
  ({rms(m09, "wind1", "adrc")} m). PID's integral removes it too, but at ki = {pid.ki:g} it takes
  longer: fig09 in 1 m/s settles in {settle(m09, "wind1", "pid")} s against ADRC's
  {settle(m09, "wind1", "adrc")} s.
- **3 m/s needs command authority.** With the default limit of 3 m/s the command that holds a vehicle against a
  3 m/s drift is the whole limit, and nothing is left to correct an error: measured on fig09 at the default
  limit, the steady RMS error is {limited}: none of the three holds the formation. The `wind3` rows therefore
  raise every controller's horizontal limit to 5 m/s.
- **Gusts.** 0.5 m/s gusts move the vehicles by more than the 0.3 m tolerance whatever the controller, so
  "never" settled is expected; ADRC keeps the smaller RMS error (fig09: {rms(m09, "gusts", "adrc")} m against P
  {rms(m09, "gusts", "p")} m and PID {rms(m09, "gusts", "pid")} m). The smallest separation in gusts was
  {gust_sep:.2f} m, close to the 1 m collision distance: gusts are what the repulsion is for.
- **Noise.** With 5 cm position noise ADRC's error is the larger one (fig09: {rms(m09, "noise", "adrc")} m
  against P {rms(m09, "noise", "p")} m): an observer of bandwidth w0 = {adrc.w0:g} rad/s passes
  more measurement noise into the command than a proportional gain of {kp:g} 1/s. That is the price of its fast
  disturbance rejection; a lower w0 trades one for the other.
- **PID and the repulsion (fig12).** The crossing vehicles hold each other off their slots for seconds; the PID
  integral accumulates that error, and its back-calculation anti-windup (which bleeds the integral towards the
  command actually applied, repulsion included) adds to it, so the integral unwinds slowly afterwards: still-air
  settling {settle(m12, "still", "pid")} s against ADRC's {settle(m12, "still", "adrc")} s. With the
  back-calculation practically off (tracking time 100 s) PID settles in {_number(no_backcalc.settle_s, 2)} s:
  both effects count. ADRC's observer is fed the applied command, so it does not read the repulsion as a
  disturbance and has no integral of the error to unwind.
- **What the wind is here.** The simulated vehicles take wind as a drift velocity that their own velocity loop
  does not reject (`swarmctl/control/dynamics.py`): exactly the total disturbance f(t) of the paper's eq. 3. A
  real PX4 velocity controller has integral action of its own and rejects part of a steady wind before our
  position controller sees it, so on hardware P's offset would be smaller than d/kp; the ranking should hold,
  the factor may not.
- **Overshoot in fig12** (about 1 m for every controller) is the repulsion pushing vehicles past their slots
  while they cross, not the controllers: in fig10 (no encounter) ADRC's overshoot is
  {_number(_pick(results, "fig10-triangle-to-wedge", "still", "adrc").overshoot_m, 3)} m.
"""


# --------------------------------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarmctl compare`` (shared by ``python -m swarmctl.compare``)."""
    parser.add_argument("--missions", nargs="+", default=list(DEFAULT_MISSIONS), metavar="MISSION")
    parser.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    parser.add_argument(
        "--controllers", nargs="+", default=list(CONTROLLER_KINDS), choices=list(CONTROLLER_KINDS)
    )
    parser.add_argument(
        "--out", metavar="DIR", help="write the comparison figures and every flight's log here"
    )
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="flights in parallel")
    parser.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    parser.add_argument(
        "--tune", action="store_true", help="rerun the gain search for P and PID and print it"
    )
    parser.add_argument("--results", metavar="DOCS", help="regenerate DOCS/results.md and DOCS/figures/")
    parser.add_argument("--quick-bench", action="store_true", help="with --results: `swarmctl bench --quick`")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m swarmctl.compare",
        description="Fly missions with ADRC, P and PID under wind, gusts and noise; print a markdown table.",
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """``swarmctl compare`` with parsed options."""
    if args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs}: allowed: 1 or more")
    if args.results:
        print(write_results(args.results, quick_bench=args.quick_bench, jobs=args.jobs))
        return 0
    if args.tune:
        missions = args.missions if args.missions != list(DEFAULT_MISSIONS) else list(TUNE_MISSIONS)
        chosen, rows, adrc_settle = tune(missions, jobs=args.jobs)
        print(format_tuning(rows, adrc_settle))
        print()
        print(format_gains(chosen))
        return 0
    out = Path(args.out) if args.out else None
    results = compare(
        args.missions,
        args.conditions,
        args.controllers,
        log_root=None if out is None else out / "logs",
        jobs=args.jobs,
    )
    print(format_conditions(args.conditions))
    print()
    print(format_gains(controllers=args.controllers))
    print()
    print(format_table(results))
    for check in check_claim(results):
        print()
        print(check.text())
    if out is not None:
        for path in plot_comparison(results, out):
            print(path)
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                [{k: v for k, v in r.__dict__.items() if not k.startswith("series")} for r in results],
                indent=2,
                default=str,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
