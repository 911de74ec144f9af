"""Flying the comparison: the conditions, the gains, one mission variant flown and measured, and the grid of
flights (mission x condition x controller). What the metrics mean is in :mod:`swarmctl.study.compare`."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmctl import clock
from swarmctl.control.adrc import AdrcParams
from swarmctl.control.baselines import PidParams, PParams
from swarmctl.control.dynamics import WindParams
from swarmctl.control.law import CONTROLLER_KINDS, ControllerParams
from swarmctl.errors import ConfigError

if TYPE_CHECKING:
    from swarmctl.mission import Mission
    from swarmctl.vehicles.mock import MockSwarm

__all__ = [
    "CONDITIONS",
    "DEFAULT_MISSIONS",
    "STEADY_S",
    "TUNED_GAINS",
    "Condition",
    "FlightMetrics",
    "compare",
    "fly_variant",
    "load_mission",
    "shipped",
    "variant",
]

# The mission loader loads only when something flies, so that building the command line stays fast.


def load_mission(path: str | Path) -> Mission:
    """A mission file, or a shipped mission by its name (``fig09-row-keeping``), as the fidelity study takes them."""
    from swarmctl.mission import load_mission as load

    name = Path(path)
    if not name.exists() and name.parent == Path(".") and name.suffix == "":
        candidate = shipped(f"{name}.yaml")
        if candidate.is_file():
            return load(candidate)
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
STEADY_S = 10.0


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

# Chosen by `python -m swarmctl.study.compare --tune` (the search and its table are in docs/results.md).
TUNED_GAINS: dict[str, ControllerParams] = {
    "adrc": AdrcParams(),
    "p": PParams(kp=1.0),
    "pid": PidParams(kp=2.0, ki=0.1, kd=0.2),
}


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

    swarm: MockSwarm
    t: list[float]
    true: list[np.ndarray]
    desired: list[np.ndarray]

    def __call__(self, t: float, positions: np.ndarray, desired: np.ndarray) -> None:
        self.t.append(t)
        self.true.append(self.swarm.dynamics.position.copy())
        self.desired.append(np.array(desired, dtype=float, copy=True))


async def _fly(mission: Mission, log_dir: Path | None) -> tuple[dict[str, Any], _Recorder, float]:
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
    from swarmctl.report.log import FlightLog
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
        from swarmctl.report.flight_data import write_mission_info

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
