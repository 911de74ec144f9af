"""How well the PX4 model predicts PX4: replay a recording of real PX4's answer to velocity setpoints.

``python -m swarmctl.fidelity [RECORDING.csv] [--fit]`` replays every setpoint of a recording (made by
``record_velocity_steps.py`` against real PX4 SITL: one row per LOCAL_POSITION_NED sample with the setpoint in
force when it arrived) through :class:`~swarmctl.control.dynamics.PointMassDynamics` and prints, per phase of the
recording, the RMS error of the model's velocity and of its displacement over the phase against PX4's.
``--fit`` first fits the airframe and delay fields of :class:`DynamicsParams` (drag, attitude and thrust lags,
setpoint delay; PX4's own gains stay PX4's) by least squares and prints them.

The recording's clock is PX4's ``time_boot_ms``: SIH runs a few percent slower than wall time, and the
vehicle's dynamics run on PX4's clock. Default recording: ``../shared/px4/flights/velocity-step-response.csv``
beside the project.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics
from swarmctl.errors import ConfigError

__all__ = ["DEFAULT_RECORDING", "FIT_FIELDS", "Recording", "fit", "load_recording", "main", "phase_errors", "replay"]

DEFAULT_RECORDING = Path(__file__).resolve().parents[1].parent / "shared/px4/flights/velocity-step-response.csv"
FIT_FIELDS = ("drag_xy", "drag_z", "attitude_tau_s", "thrust_tau_s", "setpoint_delay_s")
"""The model fields a fit may change: the airframe's and the link's, never PX4's own parameters."""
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
        raise ConfigError(f"{path}: the recording needs phases {first!r} to {last!r}; it has {', '.join(names)}")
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


def fit(recording: Recording, start: DynamicsParams | None = None) -> DynamicsParams:
    """Least-squares fit of :data:`FIT_FIELDS` to the recording's velocities (PX4's gains kept)."""
    from scipy.optimize import least_squares

    base = start or DynamicsParams()
    x0 = np.array([getattr(base, name) for name in FIT_FIELDS])
    lower = np.array([0.0, 0.0, 0.005, 0.001, 0.0])
    upper = np.array([5.0, 5.0, 1.0, 0.5, 0.3])

    def residual(x: np.ndarray) -> np.ndarray:
        params = replace(base, **dict(zip(FIT_FIELDS, map(float, x))))
        return (replay(recording, params)[1] - recording.velocity).ravel()

    result = least_squares(residual, np.clip(x0, lower, upper), bounds=(lower, upper), diff_step=np.full(len(FIT_FIELDS), 1e-2), max_nfev=60)
    return replace(base, **dict(zip(FIT_FIELDS, map(float, result.x))))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarmctl.fidelity", description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", nargs="?", type=Path, default=DEFAULT_RECORDING)
    parser.add_argument("--fit", action="store_true", help="fit the airframe and delay fields first")
    args = parser.parse_args(argv)
    try:
        recording = load_recording(args.recording)
        params = DynamicsParams()
        if args.fit:
            params = fit(recording)
            print("fitted: " + ", ".join(f"{name} = {getattr(params, name):.3f}" for name in FIT_FIELDS))
    except ConfigError as exc:
        print(f"swarmctl fidelity: {exc}", file=sys.stderr)
        return 2
    print(f"replay of {args.recording.name} ({len(recording.t)} samples) through the PX4 model")
    print(f"{'phase':<14} {'velocity RMS':>13} {'displacement RMS':>17}")
    for name, v_rms, p_rms in phase_errors(recording, params):
        print(f"{name:<14} {v_rms:>9.3f} m/s {p_rms:>15.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
