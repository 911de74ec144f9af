"""How well the PX4 model predicts PX4: replay a recording of real PX4's answer to velocity setpoints.

``python -m swarmctl.study.fidelity [RECORDING.csv] [--fit]`` replays every setpoint of a recording (made by
``record_velocity_steps.py`` against real PX4 SITL: one row per LOCAL_POSITION_NED sample with the setpoint in
force when it arrived) through :class:`~swarmctl.control.dynamics.PointMassDynamics` and prints, per phase of the
recording, the RMS error of the model's velocity and of its displacement over the phase against PX4's.
``--fit`` first fits the airframe and delay fields of :class:`DynamicsParams` (drag, attitude and thrust lags,
setpoint delay; PX4's own gains stay PX4's) by least squares and prints them.

``python -m swarmctl.study.fidelity --missions [NAME ...] [--backends mock,sim,px4] [--flights K] [--first F]`` flies the shipped
missions on every backend from the same spawn (the mission's ``spawn``, about its ``origin``) and prints, per
formation step, settle time, overshoot and RMS error after settling, with the ratio of each backend to real PX4
SITL: the mock at ``--speed max`` and ``swarmctl sim`` over MAVSDK, both with real PX4 SITL's estimator drift
(``--drift``, 0.2 m/s), and real PX4 SITL (``sitl/px4_sitl.py start --layout``) where ``PX4_DIR`` is set.

The recording's clock is PX4's ``time_boot_ms``: SIH runs a few percent slower than wall time, and the
vehicle's dynamics run on PX4's clock. Default recording: ``../shared/px4/flights/velocity-step-response.csv``
beside the project.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from itertools import pairwise
from pathlib import Path

import numpy as np
from scipy.signal import resample_poly

from swarmctl.argv import ArgumentParser, run_main
from swarmctl.control.dynamics import (
    MODEL_FIELDS,
    PX4_SITL_ESTIMATOR,
    DynamicsParams,
    PointMassDynamics,
    model_option,
)
from swarmctl.errors import ConfigError
from swarmctl.frames import GeoPoint, ned_to_geodetic
from swarmctl.report.flight_data import FlightData, read_log
from swarmctl.study.machine import machine_text
from swarmctl.study.results_doc import check_results_folder, write_section
from swarmctl.study.signals import (
    Drift,
    LoopResponse,
    band_power,
    estimator_drift,
    frequency_response,
    loop_response,
)

__all__ = [
    "DEFAULT_RECORDING",
    "FlightFigures",
    "Recording",
    "compare_missions",
    "fit",
    "fly_backend",
    "format_comparison",
    "load_recording",
    "main",
    "phase_errors",
    "replay",
]

DEFAULT_RECORDING = Path(__file__).resolve().parents[2].parent / "shared/px4/flights/velocity-step-response.csv"
_FIRST_PHASE = "hover"
_LAST_PHASE = "chirp"


@dataclass(frozen=True)
class Recording:
    """LOCAL_POSITION_NED samples of one vehicle flying offboard velocity setpoints (all NED)."""

    t: np.ndarray
    """(K,) PX4 time of each sample (s)."""
    position: np.ndarray
    velocity: np.ndarray
    setpoint: np.ndarray
    """(K, 3) velocity setpoint in force when the sample reached the ground station."""
    phase: np.ndarray
    """(K,) name of the recording's phase at each sample."""


def load_recording(path: Path, first: str = _FIRST_PHASE, last: str = _LAST_PHASE) -> Recording:
    """The airborne part of a recording (phases ``first`` to ``last``); ConfigError naming what is wrong."""
    try:
        with path.open(newline="") as handle:
            rows = [row for row in csv.DictReader(handle) if row.get("msg") == "LPN"]
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the recording ({exc.strerror or exc})") from exc
    try:
        t = np.array([float(r["time_boot_ms"]) for r in rows]) / 1000.0
        pos = np.array([[float(r[k]) for k in ("x", "y", "z")] for r in rows])
        vel = np.array([[float(r[k]) for k in ("vx", "vy", "vz")] for r in rows])
        sp = np.array([[float(r[k]) for k in ("sp_vx", "sp_vy", "sp_vz")] for r in rows])
        phase = np.array([r["phase"] for r in rows])
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(
            f"{path}: not a velocity-step recording (need time_boot_ms, x..vz, sp_vx..sp_vz, phase): {exc}"
        ) from exc
    names = list(dict.fromkeys(phase.tolist()))
    if first not in names or last not in names:
        raise ConfigError(f"{path}: the recording needs phases {first!r} to {last!r}; it has "
                          f"{', '.join(names) if names else 'none (is it a recording of velocity steps?)'}")
    keep = np.zeros(len(phase), dtype=bool)
    keep[int(np.flatnonzero(phase == first)[0]) : int(np.flatnonzero(phase == last)[-1]) + 1] = True
    return Recording(t[keep], pos[keep], vel[keep], sp[keep], phase[keep])


def replay(recording: Recording, params: DynamicsParams) -> tuple[np.ndarray, np.ndarray]:
    """The model's (position, velocity) at each sample time, started in the recording's first state."""
    dyn = PointMassDynamics(recording.position[:1], params=params)
    dyn.ground_z = np.array([1e9])  # airborne throughout: the recording's z is relative to its EKF origin
    dyn.velocity = recording.velocity[:1].copy()
    # PX4 holds its state with the integral against drag: start it there, not at zero.
    dyn.integral = params.drag * recording.velocity[:1]
    positions = np.empty_like(recording.position)
    velocities = np.empty_like(recording.velocity)
    positions[0], velocities[0] = dyn.position[0], dyn.velocity[0]
    for k in range(1, len(recording.t)):
        dt = recording.t[k] - recording.t[k - 1]
        if dt > 0:
            dyn.step(recording.setpoint[k - 1 : k], dt)
        positions[k], velocities[k] = dyn.position[0], dyn.velocity[0]
    return positions, velocities


def phase_errors(recording: Recording, params: DynamicsParams) -> list[tuple[str, float, float]]:
    """Per phase: (name, velocity RMS error m/s, RMS error of the displacement since the phase began, m),
    and a last row ``all`` over the whole replay."""
    positions, velocities = replay(recording, params)
    rows: list[tuple[str, float, float]] = []
    for name in dict.fromkeys(recording.phase.tolist()):
        index = np.flatnonzero(recording.phase == name)
        v_rms = float(np.sqrt(np.mean((velocities[index] - recording.velocity[index]) ** 2)))
        model = positions[index] - positions[index[0]]
        real = recording.position[index] - recording.position[index[0]]
        rows.append((name, v_rms, float(np.sqrt(np.mean((model - real) ** 2)))))
    v_all = float(np.sqrt(np.mean((velocities - recording.velocity) ** 2)))
    p_all = float(np.sqrt(np.mean([r[2] ** 2 for r in rows])))
    rows.append(("all", v_all, p_all))
    return rows


def chirp_response(recording: Recording, params: DynamicsParams, phase: str = _LAST_PHASE) -> list[tuple[float, float, float, float, float]]:
    """Per 2 s of the recording's ``phase`` (a swept sine on one axis): (frequency Hz, PX4's gain, the model's
    gain, PX4's phase lag, the model's phase lag in degrees) of the velocity against the setpoint. Where the RMS
    of :func:`phase_errors` is one figure, this shows at which frequencies the model answers otherwise."""
    index = np.flatnonzero(recording.phase == phase)
    if len(index) < 2:
        raise ConfigError(f"the recording has no {phase!r} phase to measure a frequency response on")
    axis = int(np.argmax(recording.setpoint[index].std(axis=0)))
    model = replay(recording, params)[1]
    try:
        rows = frequency_response(
            recording.t[index], recording.setpoint[index, axis], [recording.velocity[index, axis], model[index, axis]]
        )
    except ValueError as exc:
        raise ConfigError(f"the recording's {phase!r} phase: {exc}") from exc
    return [(f, real[0], ours[0], real[1], ours[1]) for f, (real, ours) in rows]


def format_chirp(rows: list[tuple[float, float, float, float, float]], markdown: bool = False) -> str:
    header = ["Hz", "PX4 gain", "model gain", "PX4 lag deg", "model lag deg"]
    return _table(header, [[f"{f:.2f}", f"{g:.2f}", f"{m:.2f}", f"{lg:.0f}", f"{lm:.0f}"] for f, g, m, lg, lm in rows], markdown)


def fit(recording: Recording, start: DynamicsParams | None = None) -> DynamicsParams:
    """Least-squares fit of the :data:`~swarmctl.control.dynamics.MODEL_FIELDS` to the recording's velocities
    (PX4's gains kept)."""
    from scipy.optimize import least_squares

    base = start or DynamicsParams()
    x0 = np.array([getattr(base, name) for name in MODEL_FIELDS])
    lower = np.array([0.0, 0.0, 0.005, 0.001, 0.0])
    upper = np.array([5.0, 5.0, 1.0, 0.5, 0.3])

    def residual(x: np.ndarray) -> np.ndarray:
        params = base.with_model(dict(zip(MODEL_FIELDS, x)))
        errors: np.ndarray = (replay(recording, params)[1] - recording.velocity).ravel()
        return errors

    result = least_squares(residual, np.clip(x0, lower, upper), bounds=(lower, upper), diff_step=np.full(len(MODEL_FIELDS), 1e-2), max_nfev=60)
    return base.with_model(dict(zip(MODEL_FIELDS, result.x)))


BACKENDS = ("mock", "sim", "px4")
PROJECT = Path(__file__).resolve().parents[2]
SHIPPED = (
    "fig09-row-keeping", "fig10-triangle-to-wedge", "fig11-wedge-to-column", "fig12-wedge-to-column-repulsion",
    "tour", "planned-transitions", "wind-gusts",
)
"""Every shipped mission, in the table's order: ``--missions`` without names flies them all."""
_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(PROJECT), os.environ.get("PYTHONPATH")]))}
"""The flights run this checkout's swarmctl, whatever the current directory."""
ORIGIN = (47.397742, 8.545594, 488.0)
"""Where the compared flights happen: PX4 SITL's default home; every backend's mission ``origin``."""


@dataclass(frozen=True)
class FlightFigures:
    """What the side-by-side table shows of one flight (from its summary JSON)."""

    backend: str
    outcome: str
    settle_s: tuple[float | None, ...]
    overshoot_m: tuple[float | None, ...]
    rms_m: tuple[float | None, ...]
    min_separation_m: float | None
    collisions: int
    period_s: float = 0.0
    """The loop's period: a settle time below it says only where the step began between two ticks."""

    @classmethod
    def from_summary(cls, backend: str, summary: dict[str, object]) -> FlightFigures:
        listed = summary.get("steps")
        steps = [s for s in (listed if isinstance(listed, list) else []) if isinstance(s, dict) and s.get("kind") == "formation"]
        loop = summary.get("loop")
        rate = loop.get("rate_hz") if isinstance(loop, dict) else None
        return cls(
            backend,
            str(summary.get("outcome")),
            tuple(s.get("settle_time_s") for s in steps),
            tuple(s.get("overshoot_m") for s in steps),
            tuple(s.get("rms_error_m") for s in steps),
            summary.get("min_separation_m"),  # type: ignore[arg-type]
            int(summary.get("collisions", 0)),  # type: ignore[call-overload]
            1.0 / rate if isinstance(rate, (int, float)) and rate > 0 else 0.0,
        )


def _mission_copy(name: str, directory: Path, drift: float, flight: int = 0) -> tuple[Path, dict[str, object]]:
    """The mission about :data:`ORIGIN` with ``drift``; flight ``k`` of a series gets the mission's seed + k, so
    that the mock's drift (and noise, gusts) differ from flight to flight as real PX4's do."""
    import yaml

    text = (PROJECT / "missions" / f"{name}.yaml").read_text()
    doc = yaml.safe_load(text)
    noise = dict(doc.get("noise") or {})
    noise["estimator_drift_mps"] = drift
    extra = {"origin": {"lat": ORIGIN[0], "lon": ORIGIN[1], "alt": ORIGIN[2]}, "noise": noise,
             "seed": int(doc.get("seed", 0)) + flight}  # fmt: skip
    body = "\n".join(line for line in text.splitlines() if not line.startswith(("origin:", "noise:", "seed:")))
    path = directory / f"{name}.yaml"
    path.write_text(body + "\n" + yaml.safe_dump(extra, default_flow_style=None))
    return path, doc


def _fly(mission: Path, out: Path, args: Sequence[str]) -> dict[str, object]:
    log = out.with_suffix("")
    cmd = [sys.executable, "-m", "swarmctl", "fly", str(mission), "--quiet", "--summary", str(out), "--log", str(log), *args]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False, env=_ENV)
    except subprocess.TimeoutExpired:
        raise ConfigError(f"{mission.name}: the flight did not end within 900 s ({' '.join(cmd)})") from None
    if done.stderr:  # what the flight logged (warnings, MAVSDK's lines): why a flight that failed did
        log.mkdir(parents=True, exist_ok=True)
        (log / "stderr.txt").write_text(done.stderr)
    if not out.exists():
        said = " | ".join(done.stderr.strip().splitlines()[-3:]) or "no output"
        raise ConfigError(f"{mission.name}: the flight wrote no summary (exit {done.returncode}: {said}; {' '.join(cmd)})")
    loaded: dict[str, object] = json.loads(out.read_text())
    return loaded


def _spawn(doc: dict[str, object]) -> tuple[str, float, int]:
    spawn = doc.get("spawn") or {}
    assert isinstance(spawn, dict)
    return str(spawn.get("layout", "grid")), float(spawn.get("spacing_m", 3.0)), int(doc.get("vehicles", 4))  # type: ignore[call-overload]


def _refuse_model_on_mock(backends: Sequence[str], model: Mapping[str, float] | None) -> None:
    """The mock flies the shipped model: model fields are for the replay and the simulator only."""
    if model and "mock" in backends:
        raise ConfigError("--model: only the replay and swarmctl sim fly it; leave mock out of --backends")


def fly_backend(
    backend: str, name: str, directory: Path, drift: float, px4_dir: Path | None, flight: int = 0,
    model: Mapping[str, float] | None = None,
) -> FlightFigures:
    """Fly mission ``name`` once on ``backend`` from the mission's spawn about :data:`ORIGIN`; ``flight`` (the
    k-th of a series) seeds the mock's and the simulator's randomness (real PX4's differs by itself); ``model``:
    the simulator's :data:`MODEL_FIELDS` (``swarmctl sim --model``)."""
    from swarmctl.study.sim_process import SimProcess
    from swarmctl.vehicles.mock import spawn_positions

    _refuse_model_on_mock([backend], model)
    mission, doc = _mission_copy(name, directory, drift, flight)
    layout, spacing, n = _spawn(doc)
    out = directory / f"{name}-{backend}.json"
    if backend == "mock":
        return FlightFigures.from_summary(backend, _fly(mission, out, ["--speed", "max"]))
    if backend == "sim":
        first = ned_to_geodetic(spawn_positions(n, layout, spacing)[0], GeoPoint(*ORIGIN))
        sim_layout = {"grid": "rows"}.get(layout, layout)
        with SimProcess(n, [
            "--layout", sim_layout, "--spacing", f"{spacing:g}", "--home=" + ",".join(f"{v:.9f}" for v in first),
            "--estimator-drift", f"{drift:g}", "--seed", str(flight), "--param", "COM_OBL_RC_ACT=5",
            *(a for field, value in (model or {}).items() for a in ("--model", f"{field}={value!r}")),
        ], env=_ENV) as sim:  # fmt: skip
            connect = [a for k in range(n) for a in ("--connect", f"udpin://0.0.0.0:{sim.base_port + k}")]
            return FlightFigures.from_summary(backend, _fly(mission, out, connect))
    if px4_dir is None:
        raise ConfigError("px4: set PX4_DIR (or --px4-dir) to a PX4-Autopilot build")
    launcher = [sys.executable, str(PROJECT / "sitl" / "px4_sitl.py")]
    run_dir = directory / f"px4-{name}"
    home = ",".join(f"{v}" for v in ORIGIN)
    started = subprocess.run(
        [*launcher, "start", "--vehicles", str(n), "--px4-dir", str(px4_dir), "--layout", layout,
         "--spacing", f"{spacing:g}", f"--home={home}", "--run-dir", str(run_dir)],
        capture_output=True, text=True, check=False,
    )
    if started.returncode != 0:
        raise ConfigError(f"px4: {started.stderr.strip() or started.stdout.strip()}")
    try:
        time.sleep(12.0)  # PX4's estimator needs this long before it lets a vehicle arm
        return FlightFigures.from_summary(backend, _fly(mission, out, ["--px4", str(n)]))
    finally:
        subprocess.run([*launcher, "stop", "--run-dir", str(run_dir)], capture_output=True, check=False)


def _aggregate(values: Sequence[tuple[float | None, ...]]) -> list[tuple[float | None, float | None]]:
    """Per formation step over flights: (median, worst) of the values; None where a flight never settled."""
    steps = max((len(v) for v in values), default=0)
    out: list[tuple[float | None, float | None]] = []
    for k in range(steps):
        # Flights that ended before step k (an abort) are not in its figures; their outcome is in the table.
        column = [v[k] for v in values if k < len(v)]
        if any(c is None for c in column):
            out.append((None, None))
        else:
            numbers = np.array(column, dtype=float)
            out.append((float(np.median(numbers)), float(numbers.max())))
    return out


def _cell(values: list[tuple[float | None, float | None]], digits: int, flights: int) -> str:
    def one(v: float | None) -> str:
        return "never" if v is None else f"{v:.{digits}f}"

    if flights == 1:
        return ", ".join(one(m) for m, _ in values) or "-"
    return ", ".join(f"{one(m)} ({one(w)})" for m, w in values) or "-"


def _ratio(
    ours: list[tuple[float | None, float | None]], real: list[tuple[float | None, float | None]], floor: float = 0.0
) -> str:
    """Per step, our median over real PX4's; "-" where either has none or PX4's is at most ``floor``."""
    cells = ["-" if a is None or b is None or b <= floor else f"{a / b:.2f}" for (a, _), (b, _) in zip(ours, real)]
    return ", ".join(cells) or "-"


def _resolution_s(flights: Sequence[FlightFigures]) -> float:
    """The settle time below which a step settled within a tick: the longest loop period among ``flights``."""
    return max((f.period_s for f in flights), default=0.0)


def format_comparison(results: dict[str, list[FlightFigures]], markdown: bool = False) -> str:
    """One row per mission and backend: settle time, overshoot, RMS per formation step (median over the
    flights, the worst in brackets), minimum separation, collisions, and the ratio of the medians to PX4's
    per step ("-" where PX4's median settle time is at most one loop period: that step settled within a
    tick, and its figure says only where the step began between two ticks)."""
    header = ["mission", "backend", "flights", "outcomes", "settle s", "overshoot m", "RMS after settling m",
              "min sep m", "collisions", "settle / px4", "overshoot / px4"]
    rows: list[list[str]] = []
    for name, flights in results.items():
        by_backend: dict[str, list[FlightFigures]] = {}
        for f in flights:
            by_backend.setdefault(f.backend, []).append(f)
        real = by_backend.get("px4")
        real_settle = _aggregate([f.settle_s for f in real]) if real else []
        real_over = _aggregate([f.overshoot_m for f in real]) if real else []
        for backend, runs in by_backend.items():
            settle = _aggregate([f.settle_s for f in runs])
            over = _aggregate([f.overshoot_m for f in runs])
            rms = _aggregate([f.rms_m for f in runs])
            seps = [f.min_separation_m for f in runs if f.min_separation_m is not None]
            outcomes = ", ".join(f"{n} {o}" for o, n in _counts([f.outcome for f in runs]))
            rows.append([
                name, backend, str(len(runs)), outcomes,
                _cell(settle, 1, len(runs)), _cell(over, 2, len(runs)), _cell(rms, 3, len(runs)),
                f"{min(seps):.2f}" if seps else "-", str(sum(f.collisions for f in runs)),
                _ratio(settle, real_settle, _resolution_s(real)) if real and backend != "px4" else "",
                _ratio(over, real_over) if real and backend != "px4" else "",
            ])
    return _table(header, rows, markdown)


def _table(header: list[str], rows: list[list[str]], markdown: bool) -> str:
    """``rows`` under ``header``: a markdown table, or columns padded to their widest cell."""
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)] if rows else [len(h) for h in header]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    return "\n".join(lines + ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows])


def median_agreement(
    values: Sequence[tuple[float | None, ...]], reference: Sequence[tuple[float | None, ...]] | None = None,
    per_set: int = 5, tolerance: float = 0.25, draws: int = 2000, seed: int = 0, floor: float = 0.0,
) -> list[float | None]:
    """How well a median over ``per_set`` flights predicts another, per formation step: the share of random
    draws of ``per_set`` flights of ``values`` (one tuple per flight) and ``per_set`` flights of ``reference``
    whose medians are within ``tolerance`` of each other (the ratio of the first to the second in
    [1 - tolerance, 1 + tolerance]). Without ``reference``, the two sets are disjoint sets of ``values``: how
    reproducible the median is. A step a flight never settled (None) counts as the longest: two medians that
    both never settled agree, one that did and one that did not do not. None where too few flights flew the
    step, or the median of all the reference's flights is at most ``floor`` (zero, or below what the figure
    resolves: the same rule as the ratio of the medians)."""
    rng = np.random.default_rng(seed)
    steps = max((len(v) for v in values), default=0)
    out: list[float | None] = []

    def column(flights: Sequence[tuple[float | None, ...]], k: int) -> np.ndarray:
        return np.array([math.inf if v[k] is None else v[k] for v in flights if k < len(v)], dtype=float)

    def draw(flights: int, count: int) -> np.ndarray:
        """``draws`` random choices of ``count`` distinct flights of ``flights``, one row each."""
        return np.argsort(rng.random((draws, flights)), axis=1)[:, :count]

    for k in range(steps):
        own = column(values, k)
        other = own if reference is None else column(reference, k)
        enough = len(own) >= 2 * per_set if reference is None else min(len(own), len(other)) >= per_set
        if not enough or not np.median(other) > floor:
            out.append(None)
            continue
        if reference is None:
            picks = draw(len(own), 2 * per_set)
            first, second = np.median(own[picks[:, :per_set]], axis=1), np.median(own[picks[:, per_set:]], axis=1)
        else:
            first = np.median(own[draw(len(own), per_set)], axis=1)
            second = np.median(other[draw(len(other), per_set)], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = first / second
        agree = ((ratio >= 1.0 - tolerance) & (ratio <= 1.0 + tolerance)) | (first == second)
        out.append(float(np.mean(agree)))
    return out


def format_agreement(results: dict[str, list[FlightFigures]], markdown: bool = False) -> str:
    """Per mission with at least ten completed real-PX4 flights: how often two sets of five of them agree
    within 25 % on each step's overshoot and settle time, how often a set of five of each other backend's
    agrees with a set of five of real PX4's, and, for a backend with ten or more, two sets of five of its own
    (:func:`median_agreement`): the yardstick for the ratio columns of :func:`format_comparison`, and the
    ratios' own chance of landing within 25 %."""
    header = ["mission", "sets of five", "flights", "overshoot within 25 %", "settle within 25 %"]
    rows: list[list[str]] = []

    def shares(values: list[float | None]) -> str:
        return ", ".join("-" if v is None else f"{v * 100:.0f} %" for v in values) or "-"

    for name, flights in results.items():
        completed = [f for f in flights if f.outcome == "completed"]
        real = [f for f in completed if f.backend == "px4"]
        if len(real) < 10:
            continue
        tick = _resolution_s(real)
        rows.append([name, "px4 against px4", str(len(real)),
                     shares(median_agreement([f.overshoot_m for f in real])),
                     shares(median_agreement([f.settle_s for f in real], floor=tick))])
        for backend in dict.fromkeys(f.backend for f in completed if f.backend != "px4"):
            model = [f for f in completed if f.backend == backend]
            if len(model) < 5:
                continue
            rows.append([name, f"{backend} against px4", f"{len(model)} / {len(real)}",
                         shares(median_agreement([f.overshoot_m for f in model], [f.overshoot_m for f in real])),
                         shares(median_agreement([f.settle_s for f in model], [f.settle_s for f in real], floor=tick))])
            if len(model) >= 10:  # how much of a model's score is its own five flights' spread
                rows.append([name, f"{backend} against {backend}", str(len(model)),
                             shares(median_agreement([f.overshoot_m for f in model])),
                             shares(median_agreement([f.settle_s for f in model], floor=tick))])
    if not rows:
        return "(no mission has ten completed real-PX4 flights among these)"
    return _table(header, rows, markdown)


def _counts(items: Sequence[str]) -> list[tuple[str, int]]:
    seen: dict[str, int] = {}
    for item in items:
        seen[item] = seen.get(item, 0) + 1
    return list(seen.items())


def flight_folder(backend: str, flight: int) -> str:
    """The folder a series keeps flight ``flight`` of ``backend`` in: ``BACKEND-K``."""
    return f"{backend}-{flight}"


def compare_missions(
    names: Sequence[str],
    backends: Sequence[str],
    flights: int,
    drift: float,
    px4_dir: Path | None,
    keep: Path | None = None,
    first: int = 0,
    model: Mapping[str, float] | None = None,
) -> dict[str, list[FlightFigures]]:
    """Fly every mission ``flights`` times on every backend, numbered from ``first`` (the number seeds the
    mock's and the simulator's randomness, so a second series from ``first = flights`` draws afresh); ``keep``:
    a folder that keeps the summaries; ``model``: the simulator's :data:`MODEL_FIELDS`."""
    results: dict[str, list[FlightFigures]] = {}
    with tempfile.TemporaryDirectory(prefix="swarmctl-fidelity-") as scratch:
        tmp = str(keep) if keep is not None else scratch
        for name in names:
            for backend in backends:
                for k in range(first, first + flights):
                    directory = Path(tmp) / flight_folder(backend, k)
                    directory.mkdir(parents=True, exist_ok=True)
                    figures = fly_backend(backend, name, directory, drift, px4_dir, k, model)
                    results.setdefault(name, []).append(figures)
                    print(f"  {name} on {backend} ({k + 1 - first}/{flights}): {figures.outcome}", file=sys.stderr, flush=True)
    return results


RESULTS_BEGIN = "<!-- fidelity: begin (python -m swarmctl.study.fidelity writes this section) -->"
RESULTS_END = "<!-- fidelity: end -->"


def load_saved(folders: Sequence[Path]) -> dict[str, list[FlightFigures]]:
    """The flights kept by ``--out`` in ``folders`` (``BACKEND-K/NAME-BACKEND.json``), by mission."""
    results: dict[str, list[FlightFigures]] = {}
    for folder in folders:
        for path in sorted(folder.glob("*-*/*.json")):
            backend = path.parent.name.rsplit("-", 1)[0]
            name = path.stem.removesuffix(f"-{backend}")
            if backend in BACKENDS and path.stem.endswith(f"-{backend}"):
                results.setdefault(name, []).append(FlightFigures.from_summary(backend, json.loads(path.read_text())))
    order = {b: i for i, b in enumerate(BACKENDS)}
    return {
        name: sorted(flights, key=lambda f: order[f.backend])
        for name, flights in sorted(results.items(), key=lambda item: SHIPPED.index(item[0]) if item[0] in SHIPPED else 99)
    }


@dataclass(frozen=True, eq=False)
class KeptLog:
    """A flight kept by ``--out`` that logged its ticks: its backend, summary and log."""

    backend: str
    summary: dict[str, object]
    log: FlightData

    @property
    def rate_hz(self) -> float:
        """The loop rate the flight was flown at (its summary's), else its ticks' median rate."""
        loop = self.summary.get("loop")
        rate = loop.get("rate_hz") if isinstance(loop, dict) else None
        if isinstance(rate, (int, float)) and rate > 0:
            return float(rate)
        return 1.0 / float(np.median(np.diff(self.log.t))) if len(self.log.t) > 1 else math.nan


def kept_logs(folders: Sequence[Path], flown: Collection[tuple[str, str]] | None = None) -> list[KeptLog]:
    """Every flight in ``folders`` (``BACKEND-K/NAME-BACKEND.json`` beside its log ``NAME-BACKEND/``) whose log
    has ticks, read once; ``flown``: only these (``BACKEND-K``, ``NAME``) flights. The mock flies a mission's
    wind as a drift its telemetry does not show either, so its flights in wind are left out: only the mock flies
    wind here."""
    kept = []
    for folder in folders:
        for summary_path in sorted(folder.glob("*-*/*-*.json")):
            backend = summary_path.parent.name.rsplit("-", 1)[0]
            log = summary_path.with_suffix("")
            if backend not in BACKENDS or not summary_path.stem.endswith(f"-{backend}") or not (log / "ticks.csv").is_file():
                continue
            if flown is not None and (summary_path.parent.name, summary_path.stem.removesuffix(f"-{backend}")) not in flown:
                continue
            summary = json.loads(summary_path.read_text())
            if backend == "mock" and _windy(summary):
                continue
            kept.append(KeptLog(backend, summary, read_log(log)))
    return kept


def _windy(summary: dict[str, object]) -> bool:
    """Whether a flight's summary says its mission flies wind or gusts."""
    wind = summary.get("wind")
    if not isinstance(wind, dict):
        return False
    return any(float(v) != 0.0 for v in wind.get("mean") or []) or float(wind.get("gust_std") or 0.0) > 0.0


def _airborne_tracks(log: FlightData, above_m: float = 2.0, trim_s: float = 2.0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per vehicle: (t, position, reported velocity) from ``trim_s`` after it first was ``above_m`` up to
    ``trim_s`` before it last was: the flying part, without takeoff and touchdown."""
    tracks = []
    for k in range(len(log.names)):
        seen = np.isfinite(log.position[:, k]).all(axis=1) & np.isfinite(log.velocity[:, k]).all(axis=1)
        t, position, velocity = log.t[seen], log.position[seen, k], log.velocity[seen, k]
        up = np.flatnonzero(-position[:, 2] > above_m)
        if len(up) < 2:
            continue
        keep = (t >= t[up[0]] + trim_s) & (t <= t[up[-1]] - trim_s)
        if keep.sum() >= 2:
            tracks.append((t[keep], position[keep], velocity[keep]))
    return tracks


def saved_drift(logs: Sequence[KeptLog]) -> dict[str, Drift]:
    """Per backend, the estimator drift (:func:`~swarmctl.study.signals.estimator_drift`) of ``logs``."""
    tracks: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for kept in logs:
        tracks.setdefault(kept.backend, []).extend(_airborne_tracks(kept.log))
    drifts = {}
    for backend in BACKENDS:
        if backend in tracks:
            try:
                drifts[backend] = estimator_drift(tracks[backend])
            except ValueError:
                continue  # no flight of this backend long enough to measure
    return drifts


RINGING_BAND_HZ = (0.7, 1.5)
"""Where real PX4's formation loop rings while holding (its command's power peaks at 0.83-1.0 Hz)."""


def _holding_windows(summary: dict[str, object], settle_s: float = 1.0) -> list[tuple[float, float]]:
    """(start, end) of each fixed-time hold that began settled: from a second in to the next step's start."""
    listed = summary.get("steps")
    steps = [s for s in (listed if isinstance(listed, list) else []) if isinstance(s, dict)]
    windows = []
    for step, after in pairwise(steps):
        settled = step.get("settle_time_s")
        if step.get("kind") == "hold" and settled is not None and settled < 0.1 and "until" not in str(step.get("name")):
            windows.append((float(step["t_start_s"]) + settle_s, float(after["t_start_s"])))
    return windows


LOOP_RESPONSE_HZ = (0.3, 1.6)
"""The band the loop's own response is shown over: below it the holds are too short to tell, above it the
command has little power and real PX4's velocity answers it mostly with noise (coherence under a half)."""


ANALYSIS_RATE_HZ = 20.0
"""The rate the holds are measured at: each flight's ticks are resampled to it from the loop rate it was flown at
(every shipped mission's is 20 Hz), so that flights at different rates pool."""


def _resampled(samples: np.ndarray, rate_hz: float, to_hz: float) -> np.ndarray:
    """``samples`` (evenly spaced at ``rate_hz``, along the first axis) at ``to_hz``, through a polyphase
    anti-aliasing filter (unchanged if the rates are equal)."""
    if rate_hz == to_hz:
        return samples
    ratio = Fraction(to_hz / rate_hz).limit_denominator(1000)
    return np.asarray(resample_poly(samples, ratio.numerator, ratio.denominator, axis=0, padtype="line"))


def _holds(logs: Sequence[KeptLog], rate_hz: float) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """(backend, north and east command (K, 2), north and east reported velocity (K, 2)) at ``rate_hz`` of every
    vehicle in every fixed-time hold of a settled formation in ``logs`` that lasted at least 4 s with a finite
    command. A flight whose loop rate could not show the band the holds are measured over (under twice
    :data:`LOOP_RESPONSE_HZ`'s top) is left out."""
    for kept in logs:
        log, flown_hz = kept.log, kept.rate_hz
        if not flown_hz >= 2 * LOOP_RESPONSE_HZ[1]:
            continue
        for start, end in _holding_windows(kept.summary):
            for k in range(len(log.names)):
                inside = (log.t >= start) & (log.t < end) & np.isfinite(log.command[:, k, :2]).all(axis=1)
                if inside.sum() >= 4 * flown_hz:
                    yield (kept.backend, _resampled(log.command[inside, k, :2], flown_hz, rate_hz),
                           _resampled(log.velocity[inside, k, :2], flown_hz, rate_hz))  # fmt: skip


def saved_ringing(logs: Sequence[KeptLog], rate_hz: float = ANALYSIS_RATE_HZ) -> dict[str, tuple[float, int]]:
    """Per backend: the share of the horizontal command's power within :data:`RINGING_BAND_HZ` while holding a
    settled formation (every fixed-time hold of ``logs``, every vehicle, north and east pooled), and how many
    hold-vehicle windows it is over."""
    sums: dict[str, list[float]] = {}
    for backend, command, _ in _holds(logs, rate_hz):
        total = sums.setdefault(backend, [0.0, 0.0, 0.0])
        for axis in range(2):
            band, power = band_power(command[:, axis], rate_hz, *RINGING_BAND_HZ)
            total[0] += band
            total[1] += power
        total[2] += 1
    return {b: (v[0] / v[1], int(v[2])) for b in BACKENDS if (v := sums.get(b)) and v[1] > 0}


def saved_loop_response(logs: Sequence[KeptLog], rate_hz: float = ANALYSIS_RATE_HZ) -> dict[str, LoopResponse]:
    """Per backend: the reported horizontal velocity against the formation loop's own command while holding
    (:func:`~swarmctl.study.signals.loop_response` over every hold-vehicle window and both axes). On the mock
    and `swarmctl sim` it is the model's own response (checked against the model driven open loop); on real
    PX4 it is PX4's velocity loop and estimator as the controller sees them, at a hold's small amplitudes."""
    records: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for backend, command, velocity in _holds(logs, rate_hz):
        records.setdefault(backend, []).extend((command[:, axis], velocity[:, axis]) for axis in range(2))
    responses = {}
    for backend in sorted(BACKENDS, key=lambda b: b != "px4"):  # real PX4 first: the others against it
        try:
            responses[backend] = loop_response(records.get(backend, []), rate_hz)
        except ValueError:  # no hold long enough for a segment
            continue
    return responses


def format_loop_response(responses: dict[str, LoopResponse], markdown: bool = False) -> str:
    """Per frequency of :data:`LOOP_RESPONSE_HZ`: each backend's gain and lag, and its gain against real PX4's."""
    if not responses:
        return "(no hold long enough to measure the loop's response)"
    low, high = LOOP_RESPONSE_HZ
    first = next(iter(responses.values()))
    reference = responses.get("px4")
    header = ["Hz"] + [f"{b}: gain / lag deg" + (" (gain / px4's)" if reference is not None and b != "px4" else "")
                       for b in responses] + (["px4's coherence"] if reference is not None else [])
    rows = []
    for i, f in enumerate(first.frequency_hz):
        if not low <= f <= high:
            continue
        cells = [f"{f:.2f}"]
        for backend, r in responses.items():
            cell = f"{r.gain[i]:.2f} / {r.lag_deg[i]:.0f}"
            if reference is not None and backend != "px4":
                cell += f" ({r.gain[i] / reference.gain[i]:.2f})"
            cells.append(cell)
        if reference is not None:
            cells.append(f"{reference.coherence[i]:.2f}")
        rows.append(cells)
    segments = ", ".join(f"{b} {r.segments}" for b, r in responses.items())
    return _table(header, rows, markdown) + ("\n\n" if markdown else "\n") + f"(segments of {first.segment_s:g} s: {segments})"


def format_drift(drifts: dict[str, Drift], ringing: dict[str, tuple[float, int]] | None = None, markdown: bool = False) -> str:
    low, high = RINGING_BAND_HZ
    header = ["backend", "vehicle-flights", "drift std N / E / D m/s", "correlation time N / E / D s",
              f"holding: command power at {low:g}-{high:g} Hz"]
    ringing = ringing or {}
    rows = [[b, str(d.samples), " / ".join(f"{v:.2f}" for v in d.std_mps), " / ".join(f"{v:.1f}" for v in d.tau_s),
             f"{ringing[b][0] * 100:.0f} % ({ringing[b][1]} windows)" if b in ringing else "-"]
            for b, d in drifts.items()]
    return _table(header, rows, markdown) if rows else "(no kept flight logged its ticks)"


def _print_log_figures(
    drifts: dict[str, Drift], ringing: dict[str, tuple[float, int]], loop: dict[str, LoopResponse]
) -> None:
    print()
    print(format_drift(drifts, ringing))
    if loop:
        print()
        print(f"holding: reported velocity against the command sent, {LOOP_RESPONSE_HZ[0]:g}-{LOOP_RESPONSE_HZ[1]:g} Hz")
        print(format_loop_response(loop))


def results_section(
    results: dict[str, list[FlightFigures]],
    replay_rows: list[tuple[str, float, float]],
    chirp_rows: list[tuple[float, float, float, float, float]] | None = None,
    drifts: dict[str, Drift] | None = None,
    ringing: dict[str, tuple[float, int]] | None = None,
    loop: dict[str, LoopResponse] | None = None,
) -> str:
    """The markdown section of docs/results.md: the replay of PX4's step response (and its chirp's frequency
    response), the backends side by side, and each backend's estimator drift and loop response where the flights
    logged ticks."""
    chirp = "" if not chirp_rows else f"""

The chirp of the recording (1 m/s, 0.1 to 1.5 Hz on north) window by window: gain and phase lag of the
velocity against the setpoint, PX4's and the model's.

{format_chirp(chirp_rows, markdown=True)}"""
    drift = "" if not drifts else f"""

The estimator drift each backend flew in these flights: the reported position's wander from the integral of the
reported velocity (what PX4 flies without seeing it), fitted per axis as a velocity of this std and correlation
time (`signals.estimator_drift`). The mock's and `swarmctl sim`'s are the model's, the figure above; real PX4's
is measured. The last column: while each fixed-time hold of a settled formation lasted, the share of the
horizontal command's power at 0.7-1.5 Hz, where real PX4's formation loop rings.

{format_drift(drifts, ringing, markdown=True)}"""
    if loop:
        low, high = LOOP_RESPONSE_HZ
        drift += f"""

The formation loop's plant as the controller sees it, in closed loop at a hold's small amplitudes: the reported
horizontal velocity against the command sent, while each fixed-time hold of a settled formation lasted (every
vehicle, north and east; `signals.loop_response`), {low:g} to {high:g} Hz. On the mock and `swarmctl sim` this
is the model's own response.

{format_loop_response(loop, markdown=True)}"""
    replay = "\n".join(
        [f"| {'phase'} | velocity RMS (m/s) |", "|---|---|"]
        + [f"| {name} | {v:.3f} |" for name, v, _ in replay_rows]
    )
    return f"""{RESULTS_BEGIN}
## The PX4 model against real PX4 SITL

Machine: {machine_text()}. Real PX4: PX4-Autopilot main (v1.18-dev), SIH quadrotor, headless, 4 instances on this
machine, flown over MAVSDK 4.x. Regenerate with
`python -m swarmctl.study.fidelity --missions --flights 5 --results docs/` (with `PX4_DIR` set; about an hour), or
from kept flights with `--from DIR ... --results docs/`.

PX4's recorded answer to offboard velocity steps and a chirp, replayed through the model
(`python -m swarmctl.study.fidelity`): the model's velocity against PX4's, per phase of the recording.

{replay}{chirp}

The shipped missions on every backend from the same spawn (the mission's `spawn` about its `origin`; the mock
and `swarmctl sim` with PX4 SITL's estimator drift, 0.2 m/s). Per formation step: the median over the flights,
the worst in brackets; the last columns are the ratio of each backend's median to real PX4's. Only the mock
flies a mission's wind and gusts (`wind-gusts`): real PX4's SIH and `swarmctl sim` fly here without them, so that
mission's mock row is no comparison.

{format_comparison(results, markdown=True)}

How far real PX4 agrees with itself, the yardstick for the ratios above: for each mission with ten or more
completed real-PX4 flights, the share of 2000 random draws of two disjoint sets of five of them whose medians
are within 25 % of each other; for each other backend with five or more, the share of draws of five of its
flights and five of real PX4's whose medians are within 25 % (a model that flies like PX4 scores as PX4 does
against itself); and for a backend with ten or more, two sets of five of its own flights, as for real PX4.

{format_agreement(results, markdown=True)}{drift}
{RESULTS_END}"""


def write_results_section(docs: Path, section: str) -> Path:
    """Put ``section`` into ``docs/results.md``, replacing the one there (or at the end)."""
    return write_section(docs, RESULTS_BEGIN, RESULTS_END, section)


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m swarmctl.study.fidelity", description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", nargs="?", type=Path, default=DEFAULT_RECORDING)
    parser.add_argument("--fit", action="store_true", help="fit the airframe and delay fields first")
    parser.add_argument("--missions", nargs="*", metavar="NAME", help="fly missions on every backend instead")
    parser.add_argument("--backends", default="mock,sim,px4", help="comma-separated: mock, sim, px4")
    parser.add_argument("--flights", type=int, default=1, help="flights per mission and backend")
    parser.add_argument("--first", type=int, default=0, metavar="K",
                        help="number the flights from K: a second series draws fresh randomness")
    parser.add_argument("--drift", type=float, default=PX4_SITL_ESTIMATOR["estimator_drift_std_mps"],
                        help="estimator drift of the mock and the simulator, m/s")
    parser.add_argument("--px4-dir", type=Path, default=os.environ.get("PX4_DIR") or None)
    parser.add_argument("--out", type=Path, help="keep every flight's mission copy and summary here")
    parser.add_argument("--from", dest="saved", type=Path, nargs="+", help="show flights kept by --out instead")
    parser.add_argument("--results", type=Path, metavar="DOCS", help="write the section of DOCS/results.md")
    parser.add_argument("--model", action="append", default=[], metavar="NAME=VALUE",
                        help=f"replay and fly swarmctl sim with this model field ({', '.join(MODEL_FIELDS)})")
    args = parser.parse_args(argv)
    try:
        model = model_option(args.model)
        params = DynamicsParams().with_model(model)
        if args.results is not None:
            check_results_folder(args.results)
        if args.saved:
            results = load_saved(args.saved)
            if not results:
                raise ConfigError(f"--from: no kept flights in {', '.join(map(str, args.saved))}")
            logs = kept_logs(args.saved)
            drifts, ringing, loop = saved_drift(logs), saved_ringing(logs), saved_loop_response(logs)
            print(format_comparison(results))
            print()
            print(format_agreement(results))
            _print_log_figures(drifts, ringing, loop)
            if args.results:
                recording = load_recording(args.recording)
                section = results_section(results, phase_errors(recording, params),
                                          chirp_response(recording, params), drifts, ringing, loop)
                print(f"wrote {write_results_section(args.results, section)}")
            return 0
        if args.missions is not None:
            backends = [b.strip() for b in args.backends.split(",") if b.strip()]
            unknown = sorted(set(backends) - set(BACKENDS))
            if unknown or not backends:
                raise ConfigError(f"--backends: {', '.join(unknown) or 'none'} not allowed; use {', '.join(BACKENDS)}")
            _refuse_model_on_mock(backends, model)  # before any flight (fly_backend refuses it too)
            if "px4" in backends and args.px4_dir is None:
                backends.remove("px4")
                print("px4: skipped (set PX4_DIR or --px4-dir to fly real PX4 SITL)", file=sys.stderr)
            if not 1 <= args.flights <= 20:
                raise ConfigError(f"--flights must be 1 to 20, got {args.flights}")
            if not 0 <= args.first <= 1000:
                raise ConfigError(f"--first must be 0 to 1000, got {args.first}")
            names = args.missions or list(SHIPPED)
            missing = [n for n in names if not (PROJECT / "missions" / f"{n}.yaml").exists()]
            if missing:
                raise ConfigError(f"--missions: no mission {', '.join(missing)} in {PROJECT / 'missions'}")
            with tempfile.TemporaryDirectory(prefix="swarmctl-fidelity-") as scratch:
                # The logs are read after the flights, so they are kept until then even without --out.
                kept = args.out if args.out is not None else Path(scratch)
                results = compare_missions(names, backends, args.flights, args.drift, args.px4_dir, kept, args.first, model)
                # This run's flights only, as in the table: what the folder kept before (a first series) is --from's.
                flights = range(args.first, args.first + args.flights)
                logs = kept_logs([kept], {(flight_folder(b, k), n) for b in backends for k in flights for n in names})
                drifts, ringing, loop = saved_drift(logs), saved_ringing(logs), saved_loop_response(logs)
            print(format_comparison(results))
            print()
            print(format_agreement(results))
            if drifts:
                _print_log_figures(drifts, ringing, loop)
            if args.results:
                recording = load_recording(args.recording)
                section = results_section(results, phase_errors(recording, params),
                                          chirp_response(recording, params), drifts, ringing, loop)
                print(f"wrote {write_results_section(args.results, section)}")
            return 0
        recording = load_recording(args.recording)
        if args.fit:
            params = fit(recording, params)
            print("fitted: " + " ".join(f"--model {name}={getattr(params, name):.3f}" for name in MODEL_FIELDS))
    except ConfigError as exc:
        print(f"swarmctl fidelity: {exc}", file=sys.stderr)
        return 2
    print(f"replay of {args.recording.name} ({len(recording.t)} samples) through the PX4 model")
    print(f"{'phase':<14} {'velocity RMS':>13} {'displacement RMS':>17}")
    for name, v_rms, p_rms in phase_errors(recording, params):
        print(f"{name:<14} {v_rms:>9.3f} m/s {p_rms:>15.3f} m")
    if _LAST_PHASE in recording.phase:
        print()
        print(f"frequency response in the {_LAST_PHASE} (velocity against setpoint, per 2 s)")
        try:
            print(format_chirp(chirp_response(recording, params)))
        except ConfigError as exc:
            print(f"swarmctl fidelity: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    run_main(main, "python -m swarmctl.study.fidelity")
